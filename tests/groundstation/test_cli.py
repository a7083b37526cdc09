"""The CLI's conventions, as a new user meets them: `python -m groundstation`, --version, help
with an example, exit codes with one-line errors, pipes, no overwritten logs, the packaged
configs, `config show`, colour only on a terminal (issue: the operator's tool)."""

from __future__ import annotations

import argparse
import io
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

import groundstation
from groundstation.cli import HANDLERS, build_parser, config_yaml_lines, main
from groundstation.cli_parser import COMMANDS
from groundstation.config import load_config, to_plain
from groundstation.console.style import colour_enabled, paint, styled_printer
from groundstation.logs.names import default_log_path, new_log_path, unused_path
from groundstation.sim.rigid import run_simulation
from sitl.paths import configs_dir

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def _run(*argv: str, cwd: Path | None = None, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "groundstation", *argv],
        capture_output=True,
        text=True,
        cwd=cwd,
        env={**ENV, **kw.pop("env", {})},
        timeout=kw.pop("timeout", 120),
        **kw,
    )


def _one_line(text: str) -> str:
    lines = text.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in text, text
    return lines[0]


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory) -> Path:
    config = load_config()
    from groundstation.config import load_mission

    log = tmp_path_factory.mktemp("cli") / "short.mcap"
    run_simulation(config, load_mission(config.mission_path()), log_path=log, duration=1.0)
    return log


def _subcommands(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield name, sub
                yield from ((f"{name} {n}", s) for n, s in _subcommands(sub))


def test_every_command_has_options_and_a_function() -> None:
    """The parser's commands (`cli_parser`) and the CLI's functions (`cli.HANDLERS`) match,
    and each command parses to its own name."""
    assert set(HANDLERS) == set(COMMANDS) and len(COMMANDS) == 11
    parser = build_parser()
    for name in COMMANDS:
        argv = {"replay": ["x.mcap"], "plot": ["x.mcap"], "info": ["x.mcap"],
                "identify": ["x.mcap"], "config": ["show"]}.get(name, [])  # fmt: skip
        assert parser.parse_args([name, *argv]).command == name


def test_python_m_groundstation_and_version() -> None:
    out = _run("--version")
    assert out.returncode == 0
    assert out.stdout.strip() == f"groundstation {groundstation.__version__}"
    from importlib.metadata import version

    assert groundstation.__version__ == version("bar-groundstation")


def test_every_option_has_help_and_every_help_ends_with_an_example() -> None:
    parser = build_parser()
    commands = dict(_subcommands(parser))
    assert {"sim", "fly", "check", "replay", "plot", "info", "bench", "configs"} <= set(commands)
    assert {"configs copy", "config show"} <= set(commands)
    for name, sub in [("groundstation", parser), *commands.items()]:
        for action in sub._actions:
            if isinstance(action, argparse._SubParsersAction):
                continue
            assert action.help and action.help != argparse.SUPPRESS, (name, action.dest)
        text = sub.format_help().rstrip().splitlines()
        example = text.index("example:")
        assert example < len(text) - 1, name
        assert all(line.startswith("  groundstation") for line in text[example + 1 :]), name


def test_fly_with_the_sim_mocap_source_exits_2_saying_what_to_set() -> None:
    out = _run("fly", "--yes")
    assert out.returncode == 2
    line = _one_line(out.stderr)
    assert "mocap.source" in line and "qualisys" in line and "udp" in line
    assert out.stdout == ""


def test_info_into_a_closed_pipe_exits_quietly(sim_log: Path) -> None:
    """`groundstation info LOG | head`: the reader is gone before the writer writes."""
    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "groundstation", "info", str(sim_log)],
            stdout=write,
            stderr=subprocess.PIPE,
            text=True,
            env=ENV,
            timeout=60,
        )
    finally:
        os.close(write)
    assert proc.stderr == ""
    assert proc.returncode == 141  # 128 + SIGPIPE, as a shell tool would


def test_info_piped_to_head(sim_log: Path) -> None:
    cmd = f"{sys.executable} -m groundstation info {sim_log} | head -1"
    out = subprocess.run(cmd, shell=True, capture_output=True, text=True, env=ENV, timeout=60)
    assert out.returncode == 0 and out.stderr == "" and len(out.stdout.splitlines()) == 1


@pytest.mark.parametrize(
    ("argv", "module", "extra"),
    [
        (["sim", "--duration", "0.1", "--live", "0"], "foxglove", "live"),
        (["plot", "LOG"], "matplotlib", "plot"),
    ],
)
def test_a_missing_optional_dependency_names_its_extra(
    sim_log: Path, tmp_path: Path, argv: list[str], module: str, extra: str
) -> None:
    argv = [str(sim_log) if a == "LOG" else a for a in argv]
    if argv[0] == "sim":
        argv += ["--log", str(tmp_path / "x.mcap")]
    code = (
        f"import sys; sys.modules[{module!r}] = None\n"  # as if not installed
        f"from groundstation.cli import main; sys.exit(main({argv!r}))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=ENV, cwd=tmp_path
    )
    assert out.returncode == 2
    line = _one_line(out.stderr)
    assert f"pip install 'bar-groundstation[{extra}]'" in line and "log error" not in line


def test_a_log_is_never_overwritten(tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    assert unused_path(log) == log
    log.write_bytes(b"x")
    assert unused_path(log) == tmp_path / "run-1.mcap"
    (tmp_path / "run-1.mcap").write_bytes(b"x")
    assert unused_path(log) == tmp_path / "run-2.mcap"
    replay = tmp_path / "run.replay.mcap"
    replay.write_bytes(b"x")
    assert unused_path(replay) == tmp_path / "run-1.replay.mcap"
    from datetime import datetime

    stamp = datetime(2026, 12, 15, 7, 5, 9)
    assert default_log_path("logs", "fly", stamp) == Path("logs/fly-20261215-070509.mcap")
    assert new_log_path(None, tmp_path, "sim").name.startswith("sim-")
    # through the command: the second run gets a suffix, the first log is untouched
    first = _run("sim", "--duration", "0.2", "--log", str(log), cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    assert log.read_bytes() == b"x" and (tmp_path / "run-2.mcap").is_file()


def test_the_timestamped_log_name_is_built_in_one_place() -> None:
    sources = [p for p in (ROOT / "groundstation").rglob("*.py") if p.name != "names.py"]
    for path in sources:
        text = path.read_text()
        assert "%Y%m%d" not in text, path
        assert not re.search(r"""f["'](sim|fly)-\{""", text), path


def test_config_is_a_path_never_a_packaged_fallback(tmp_path: Path) -> None:
    assert (configs_dir() / "paper_experiment.yaml").is_file()
    out = _run("check", "--config", "paper_experiment.yaml", cwd=tmp_path)
    assert out.returncode == 2
    line = _one_line(out.stderr)
    assert "paper_experiment.yaml: no such file" in line and "groundstation configs" in line


def test_configs_lists_and_copies_a_packaged_config(tmp_path: Path) -> None:
    out = _run("configs")
    assert out.returncode == 0
    listed = re.findall(r"^  (\S+\.yaml) ", out.stdout, re.M)
    assert {"paper_experiment.yaml", "tognon_table1.yaml", "missions/paper_experiment.yaml"} <= set(
        listed
    )
    out = _run("configs", "copy", "paper_experiment.yaml", "arena/", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    copied = tmp_path / "arena" / "paper_experiment.yaml"
    assert copied.read_bytes() == (configs_dir() / "paper_experiment.yaml").read_bytes()
    # the copy is the operator's own: it loads, with its mission beside it
    config = load_config(copied)
    assert Path(config.mission_path()).is_file()
    assert Path(config.mission_path()).is_relative_to(tmp_path)
    # a second copy over a changed file: refused, one line, exit 2, the file kept
    copied.write_text(copied.read_text() + "\n# mine\n")
    out = _run("configs", "copy", "paper_experiment", str(copied), cwd=tmp_path)
    assert out.returncode == 2 and "not overwritten" in _one_line(out.stderr)
    assert copied.read_text().endswith("# mine\n")
    out = _run("configs", "copy", "nonesuch.yaml", "x/", cwd=tmp_path)
    assert out.returncode == 2 and "nonesuch.yaml" in _one_line(out.stderr)


def test_config_show_prints_the_resolved_config_marking_the_set_values() -> None:
    out = _run(
        "config", "show", "--set", "controller.gains.ki_z=0.3", "--set", "vehicles.1.sysid=3"
    )
    assert out.returncode == 0, out.stderr
    config = load_config(None, ["controller.gains.ki_z=0.3", "vehicles.1.sysid=3"])
    assert yaml.safe_load(out.stdout) == to_plain(config)
    marked = [line.strip() for line in out.stdout.splitlines() if line.endswith("# --set")]
    assert marked == ["ki_z: 0.3  # --set", "sysid: 3  # --set"]
    # a whole section set: its line is marked; lists of mappings keep their shape
    plain = to_plain(config)
    lines = config_yaml_lines(plain, {("controller", "gains")})
    assert "  gains:  # --set" in lines and yaml.safe_load("\n".join(lines)) == plain
    bad = _run("config", "show", "--set", "controller.gains.kp=[1,2]")
    assert bad.returncode == 2 and "controller.gains.kp" in _one_line(bad.stderr)


def test_colour_only_on_a_terminal_and_no_color_respected(monkeypatch) -> None:
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    monkeypatch.delenv("NO_COLOR", raising=False)
    monkeypatch.setenv("TERM", "xterm")
    assert colour_enabled(Tty()) and not colour_enabled(io.StringIO())
    line = "PASS  mocap rate 100 Hz | FAIL link uav2 | LAND | KILLED | PASSED"
    painted = paint(line)
    assert "\x1b[32mPASS\x1b[0m" in painted and "\x1b[31mFAIL\x1b[0m" in painted
    assert "\x1b[1mLAND\x1b[0m" in painted and "\x1b[1mKILLED\x1b[0m" in painted
    assert painted.endswith("PASSED")  # whole words only
    out = Tty()
    styled_printer(out)("FAIL x")
    assert out.getvalue() == "\x1b[31mFAIL\x1b[0m x\n"
    monkeypatch.setenv("NO_COLOR", "1")
    assert not colour_enabled(Tty())
    plain = Tty()
    styled_printer(plain)("FAIL x")
    assert plain.getvalue() == "FAIL x\n"
    monkeypatch.delenv("NO_COLOR")
    monkeypatch.setenv("TERM", "dumb")
    assert not colour_enabled(Tty())


def test_no_progress_bar_or_carriage_return_in_a_pipe(sim_log: Path, tmp_path: Path) -> None:
    out = _run("replay", str(sim_log), "--out", str(tmp_path / "r.mcap"))
    assert out.returncode == 0, out.stderr
    assert "\r" not in out.stdout + out.stderr and "\x1b[" not in out.stdout + out.stderr
    assert "commands identical" in out.stdout
    # asked for (a terminal), the bar is drawn
    from groundstation.logs.replay import replay_log

    bar = io.StringIO()
    replay_log(sim_log, out=tmp_path / "r2.mcap", progress=True, stream=bar)
    assert "replay [" in bar.getvalue()


def test_bad_live_address_is_a_usage_error() -> None:
    with pytest.raises(SystemExit) as exc:
        main(["sim", "--live", "localhost:99999"])
    assert exc.value.code == 2


def test_check_json_with_monte_carlo_prints_only_json_on_stdout() -> None:
    import json

    out = _run("check", "--json", "--monte-carlo", "1")
    assert out.returncode in (0, 1), out.stderr
    assert isinstance(json.loads(out.stdout), dict)
    assert "\r" not in out.stderr  # no progress bar in a pipe


def _in_a_pty(argv: list[str], env: dict[str, str]) -> bytes:
    import pty

    parent, child = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "groundstation", *argv], stdout=child, stderr=child, env=env
    )
    os.close(child)
    out = b""
    while True:
        try:
            data = os.read(parent, 65536)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        out += data
    proc.wait(timeout=60)
    os.close(parent)
    return out


def test_check_is_coloured_on_a_terminal_only() -> None:
    env = {k: v for k, v in ENV.items() if k != "NO_COLOR"} | {"TERM": "xterm"}
    assert b"\x1b[32mPASS\x1b[0m" in _in_a_pty(["check"], env)
    assert b"\x1b[" not in _in_a_pty(["check"], env | {"NO_COLOR": "1"})
    piped = _run("check", env={"TERM": "xterm"})
    assert "PASS" in piped.stdout and "\x1b[" not in piped.stdout
