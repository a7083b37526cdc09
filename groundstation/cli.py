"""`groundstation`: sim, fly, params, check, replay, plot, info, identify, bench, configs,
config show.

One function per command: ``cmd_<name>`` runs it, its options are
`groundstation.cli_parser`'s ``_add_<name>``; adding a command is an edit in each.

Exit codes: 0 done, 1 refused or failed (check fails, pre-flight fails; a refusal prints its
reason alone, no summary), 2 bad input (config, log, a bad option such as ``--forward``, a
missing optional dependency: one line on stderr), 130 interrupted.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml

from groundstation.cli_parser import build_parser
from groundstation.config import (
    Config,
    ConfigError,
    Mission,
    check_mission_fits,
    load_config,
    load_mission,
    to_plain,
)
from groundstation.console.style import colour_enabled, paint
from groundstation.extras import MissingExtraError
from groundstation.logs.live import start_live
from groundstation.logs.names import new_log_path, unused_path
from groundstation.logs.read import LogError
from sitl.paths import configs_dir

__all__ = ["HANDLERS", "build_parser", "config_yaml_lines", "main"]

Handler = Callable[[argparse.Namespace], int]


# --- helpers --------------------------------------------------------------------------------


def _load(args: argparse.Namespace) -> tuple[Config, Mission]:
    overrides = list(args.overrides)
    if getattr(args, "seed", None) is not None:
        overrides.append(f"sim.seed={args.seed}")
    config = load_config(args.config, overrides)
    mission_file = getattr(args, "mission", None) or config.mission_path()
    mission = load_mission(mission_file)
    check_mission_fits(config, mission)
    return config, mission


def _forwards_ok(args: argparse.Namespace, config: Config) -> bool:
    """Whether `--forward` and `--forward-allow` are good; if not, says why on stderr."""
    from groundstation.flight.command import ForwardOptionError, forward_options

    try:
        forward_options(args, config)
    except ForwardOptionError as exc:
        print(f"{args.command}: {exc}", file=sys.stderr)
        return False
    return True


# --- the commands ---------------------------------------------------------------------------


def cmd_sim(args: argparse.Namespace) -> int:
    config, mission = _load(args)
    from groundstation.analysis.check import gains_refusal
    from groundstation.sim.rigid import format_summary, run_simulation

    refusal = gains_refusal(config)
    if refusal is not None and not args.allow_unstable:
        print(f"refused: {refusal} (use --allow-unstable to simulate anyway)", file=sys.stderr)
        return 1
    if args.firmware is not None and not args.wire:
        print("sim: --firmware needs --wire (the firmware flies over the wire)", file=sys.stderr)
        return 2
    if args.wire:
        from groundstation.flight.command import run_wire_dry_run

        if not _forwards_ok(args, config):  # refused before the child starts
            return 2
        return run_wire_dry_run(config, mission, args)
    if args.forward or args.forward_allow:
        print("sim: --forward needs --wire (the fast simulation has no MAVLink)", file=sys.stderr)
        return 2
    log = new_log_path(args.log, config.recorder.directory, "sim")
    live = start_live(args.live)
    try:
        print(f"simulating {args.duration or mission.duration:.0f} s of the mission; log: {log}")
        result = run_simulation(
            config, mission, log_path=log, duration=args.duration, live=live, realtime=args.realtime
        )
    finally:
        if live is not None:
            live.close()
    print(format_summary(result))
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from groundstation.analysis.check import run_check

    config, mission = _load(args)
    if config.controller.type == "admittance":
        from groundstation.analysis.tognon import admittance_check_report

        text, ok = admittance_check_report(config)
        print(paint(text, colour_enabled(sys.stdout)))
        return 0 if ok else 1
    text, code = run_check(config, json=args.json, mission=mission)
    if args.monte_carlo > 0:
        from groundstation.analysis.montecarlo import check_monte_carlo

        text, mc_code = check_monte_carlo(
            config, mission, text, args.monte_carlo, args.json, args.scheduler,
            args.workers, args.mc_out, args.min_success,
        )  # fmt: skip
        code = max(code, mc_code)
    print(text if args.json else paint(text, colour_enabled(sys.stdout)))
    if args.suggest == "k_psi" and not args.json:
        from groundstation.analysis.check import suggestion_report

        print(suggestion_report(config, mission))
    return code


def cmd_plot(args: argparse.Namespace) -> int:
    from groundstation.logs.plot import plot_logs

    print(plot_logs(args.log, args.out))
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from groundstation.logs.info import log_info

    print(log_info(args.log))
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from groundstation.logs.replay import cmd_replay as run

    args.out = unused_path(args.out or Path(args.log).with_suffix(".replay.mcap"))
    live = start_live(args.live)
    args.live_server = live
    try:
        return run(args)
    finally:
        if live is not None:
            live.close()


def cmd_identify(args: argparse.Namespace) -> int:
    from groundstation.analysis.identify import format_identification, identify, write_patch

    config = load_config(args.config) if args.config is not None else None
    ident = identify(args.log, config)
    print(format_identification(ident))
    if args.out is not None:
        write_patch(ident, args.out)
        print(f"patch: {args.out}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from groundstation.bench.measure import run_bench

    config, mission = _load(args)
    print(run_bench(config, mission, quick=args.quick, firmware=args.firmware))
    return 0


def cmd_fly(args: argparse.Namespace) -> int:
    from groundstation.flight.command import run_fly_command

    config, mission = _load(args)
    if config.mocap.source == "sim":
        print(
            "fly: mocap.source is 'sim' (simulation only): set mocap.source to qualisys or udp "
            "in your config (or --set mocap.source=qualisys); a dry run is `sim --wire`",
            file=sys.stderr,
        )
        return 2
    if not _forwards_ok(args, config):
        return 2
    return run_fly_command(config, mission, args)


def _packaged() -> list[Path]:
    root = configs_dir()
    return sorted(root.glob("*.yaml")) + sorted((root / "missions").glob("*.yaml"))


def cmd_params(args: argparse.Namespace) -> int:
    from groundstation.flight.params import run_params_command

    config = load_config(args.config, args.overrides)
    return run_params_command(
        config,
        args.vehicle,
        pull_all=args.all,
        write=args.write,
        timeout=args.timeout,
        apply=args.apply,
        yes=args.yes,
    )


def _summary_line(path: Path) -> str:
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            text = line.lstrip("# ").strip()
            return text if len(text) <= 64 else text[:61].rstrip(" ,;:") + "..."
    return ""


def cmd_configs(args: argparse.Namespace) -> int:
    root = configs_dir()
    if args.configs_action is None:
        print(f"packaged configs ({root}); copy one out with `groundstation configs copy`:")
        for path in _packaged():
            name = path.relative_to(root).as_posix()
            print(f"  {name:32s} {_summary_line(path)}")
        return 0
    by_name = {p.relative_to(root).as_posix(): p for p in _packaged()}
    by_name.update({p.stem: p for p in _packaged() if p.parent == root})
    source = by_name.get(args.name)
    if source is None:
        raise ConfigError(
            f"{args.name}: no packaged config of that name (`groundstation configs` lists them)"
        )
    dest = Path(args.dest)
    if dest.is_dir() or args.dest.endswith(("/", os.sep)) or dest.suffix not in (".yaml", ".yml"):
        dest = dest / source.name
    copies = [(source, dest)]
    if source.parent == root:
        mission = Path(str(yaml.safe_load(source.read_text()).get("mission", "")))
        if mission.parts and not mission.is_absolute() and (root / mission).is_file():
            copies.append((root / mission, dest.parent / mission))
    for src, dst in copies:
        if dst.exists() and dst.read_bytes() != src.read_bytes():
            raise ConfigError(f"{dst}: exists; not overwritten (choose another DEST)")
    for src, dst in copies:
        if not dst.exists():
            try:
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(src, dst)
            except OSError as exc:
                raise ConfigError(f"{dst}: cannot write ({exc.strerror})") from None
        print(f"{src.relative_to(root).as_posix()} -> {dst}")
    return 0


def cmd_config(args: argparse.Namespace) -> int:
    config = load_config(args.config, args.overrides)
    plain = to_plain(config)
    changed = set()
    for item in args.overrides:
        key = item.partition("=")[0]
        changed.add(tuple(key.split(".")))
    print(f"# {config.source_path}" + (" with --set (marked)" if changed else ""))
    print("\n".join(config_yaml_lines(plain, changed)))
    return 0


def config_yaml_lines(
    node: Any, marked: set[tuple[str, ...]], path: tuple[str, ...] = (), indent: str = ""
) -> list[str]:
    """`node` (plain dicts, lists, scalars) as block YAML lines; a line whose dotted path (or
    an ancestor's) is in `marked` ends with ``# --set``. Lists of scalars are flow style."""
    mark = "  # --set"
    lines: list[str] = []
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for key, value in items:
        here = (*path, str(key))
        hit = any(here[: len(m)] == m for m in marked)
        head = f"{indent}{key}:" if isinstance(node, dict) else f"{indent}-"
        if isinstance(value, dict | list) and value and not _flat(value):
            if isinstance(node, list):  # a mapping inside a list: its keys under "- "
                sub = config_yaml_lines(value, marked, here, indent + "  ")
                sub[0] = f"{indent}- " + sub[0].lstrip()
                lines += sub
            else:
                lines.append(head + (mark if here in marked else ""))
                lines += config_yaml_lines(value, marked, here, indent + "  ")
        else:
            text = yaml.safe_dump(value, default_flow_style=True, width=10**6).strip()
            text = text.removesuffix("\n...").removesuffix("...").strip()
            lines.append(f"{head} {text}" + (mark if hit else ""))
    return lines


def _flat(value: dict | list) -> bool:
    return isinstance(value, list) and not any(isinstance(v, dict | list) for v in value)


HANDLERS: dict[str, Handler] = {
    "sim": cmd_sim,
    "fly": cmd_fly,
    "params": cmd_params,
    "check": cmd_check,
    "replay": cmd_replay,
    "plot": cmd_plot,
    "info": cmd_info,
    "identify": cmd_identify,
    "bench": cmd_bench,
    "configs": cmd_configs,
    "config": cmd_config,
}
"""Each command's function, by the name `groundstation.cli_parser.COMMANDS` gives it."""


# --- entry ----------------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if hasattr(signal, "SIGXFSZ") and threading.current_thread() is threading.main_thread():
        # a file-size limit is then a write error (EFBIG) the recorder survives, not death
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        code: int = HANDLERS[args.command](args)
        sys.stdout.flush()
        return code
    except ConfigError as exc:
        print(f"config error: {exc}", file=sys.stderr)
        return 2
    except MissingExtraError as exc:
        print(f"{args.command}: {exc}", file=sys.stderr)
        return 2
    except LogError as exc:
        print(f"log error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # `groundstation info LOG | head`: the reader left; exit quietly (Python docs, "Note
        # on SIGPIPE"): point stdout at devnull so the interpreter's final flush is silent
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
