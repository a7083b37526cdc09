"""`groundstation`: sim, fly, params, check, replay, plot, info, identify, bench, configs,
config show.

One function per command: ``_add_<name>`` registers its options (each with help text, and
an example at the end of its ``--help``) and points `handler` at ``cmd_<name>``; adding a
command is a local edit. Every command that loads a config takes ``--config F`` (a path; the
packaged ones are listed by ``groundstation configs``) and ``--set dotted.key=value``.

Exit codes: 0 done, 1 refused or failed (check fails, pre-flight fails), 2 bad input (config,
log, a missing optional dependency: one line on stderr), 130 interrupted.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml

import groundstation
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
from groundstation.logs.live import LiveEndpoint, parse_live, start_live
from groundstation.logs.names import new_log_path, unused_path
from groundstation.logs.read import LogError
from sitl.paths import configs_dir

__all__ = ["build_parser", "config_yaml_lines", "main"]

Handler = Callable[[argparse.Namespace], int]


def _command(
    sub: Any, name: str, help: str, example: str, handler: Handler
) -> argparse.ArgumentParser:
    """A subcommand whose --help ends with `example` (lines of shell)."""
    p: argparse.ArgumentParser = sub.add_parser(
        name,
        help=help,
        description=help,
        epilog="example:\n" + "\n".join(f"  {line}" for line in example.splitlines()),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.set_defaults(handler=handler)
    return p


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="F",
        help="setup file (YAML); default: the packaged paper_experiment.yaml "
        "(list the packaged ones with `groundstation configs`)",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value, e.g. controller.gains.ki_z=0.3 (repeatable)",
    )


def _mission(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--mission",
        type=Path,
        default=None,
        metavar="F",
        help="mission file (YAML); default: the config's `mission`",
    )


def _live_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--live",
        type=_live_arg,
        default=None,
        metavar="[HOST:]PORT",
        help="serve the log's channels live to Foxglove over WebSocket on PORT (0: a free "
        "one), on 127.0.0.1 unless HOST is given (docs/live.md); needs the [live] extra",
    )


def _live_arg(text: str) -> LiveEndpoint:
    try:
        return parse_live(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _add_sim(sub: Any) -> None:
    p = _command(
        sub,
        "sim",
        "dry-run a mission in simulation (fast, or over the wire with --wire)",
        "groundstation sim --duration 30 --seed 1\n"
        "groundstation sim --wire --yes --duration 20 --live 8765",
        cmd_sim,
    )
    _common(p)
    _mission(p)
    p.add_argument("--duration", type=float, default=None, help="s (default: the mission's)")
    p.add_argument(
        "--log", type=Path, default=None, metavar="F", help="MCAP log path (never overwritten)"
    )
    p.add_argument("--seed", type=int, default=None, help="random seed (sets sim.seed)")
    p.add_argument("--allow-unstable", action="store_true", help="fly gains that fail check")
    p.add_argument("--wire", action="store_true", help="over loopback against python -m sitl")
    p.add_argument("--yes", action="store_true", help="answer the arming confirmation")
    p.add_argument(
        "--no-console", action="store_true", help="with --wire: plain text, no key console"
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="pace the fast simulation to wall-clock time (for watching it live)",
    )
    _live_option(p)


def _add_fly(sub: Any) -> None:
    p = _command(
        sub,
        "fly",
        "fly: pre-flight checks, arm, lift off, mission, land",
        "groundstation configs copy paper_experiment.yaml arena/\n"
        "groundstation fly --config arena/paper_experiment.yaml --live 8765",
        cmd_fly,
    )
    _common(p)
    _mission(p)
    p.add_argument(
        "--log", type=Path, default=None, metavar="F", help="MCAP log path (never overwritten)"
    )
    p.add_argument("--yes", action="store_true", help="answer the arming confirmation")
    p.add_argument("--duration", type=float, default=None, help="land after this many s")
    p.add_argument("--no-console", action="store_true", help="plain text, no key console")
    _live_option(p)


def _add_params(sub: Any) -> None:
    p = _command(
        sub,
        "params",
        "pull the vehicles' ArduCopter parameters, diff them with the config, save .param, "
        "set the config's values (--apply)",
        "groundstation params --config arena/paper_experiment.yaml --vehicle uav1 --write params/\n"
        "groundstation params --config arena/paper_experiment.yaml --apply",
        cmd_params,
    )
    _common(p)
    p.add_argument("--vehicle", action="append", default=[], help="only this one (repeatable)")
    p.add_argument("--all", action="store_true", help="every parameter, not just the checked")
    p.add_argument(
        "--write",
        type=Path,
        default=None,
        metavar="DIR",
        help="write DIR/NAME.param (the vehicle's values, a backup) and DIR/NAME.config.param "
        "(the config's values), for Mission Planner or MAVProxy",
    )
    p.add_argument(
        "--apply",
        action="store_true",
        help="set the config's values on the vehicles (PARAM_SET, each read back; refused "
        "while armed), after a confirmation",
    )
    p.add_argument("--yes", action="store_true", help="with --apply: no confirmation")
    p.add_argument("--timeout", type=float, default=None, help="s (default preflight's)")


def _add_check(sub: Any) -> None:
    p = _command(
        sub,
        "check",
        "certify the gains (Pereira & Dimarogonas; Tognon et al. for the admittance law)",
        "groundstation check --config configs/paper_experiment.yaml --json",
        cmd_check,
    )
    _common(p)
    p.add_argument("--json", action="store_true", help="print the report as JSON only")
    p.add_argument(
        "--monte-carlo",
        type=int,
        default=0,
        metavar="N",
        help="also fly N randomised simulations and report their success",
    )
    p.add_argument(
        "--seed", type=int, default=None, help="Monte Carlo seed (default: the config's sim.seed)"
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run the Monte Carlo on this Dask scheduler (default: local processes)",
    )
    p.add_argument(
        "--workers", type=int, default=None, help="local Monte Carlo processes (default: CPUs)"
    )
    p.add_argument(
        "--mc-out", type=Path, default=None, metavar="F", help="write the per-run table (CSV)"
    )
    p.add_argument(
        "--min-success",
        type=float,
        default=0.95,
        metavar="R",
        help="exit 1 when the Monte Carlo success rate is below R (default 0.95)",
    )
    p.add_argument(
        "--suggest",
        choices=("k_psi",),
        help="sweep the bar-yaw damping gain on the linearisation and suggest a value",
    )
    _mission(p)


def _add_replay(sub: Any) -> None:
    p = _command(
        sub,
        "replay",
        "recompute a log's commands and compare them with the recorded ones",
        "groundstation replay logs/sim-20261213-154049.mcap --set controller.gains.ki_z=0.3",
        cmd_replay,
    )
    p.add_argument("log", type=Path, help="the MCAP log to replay")
    _common(p)
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="F",
        help="the replay's log (default: LOG with suffix .replay.mcap; never overwritten)",
    )
    _live_option(p)


def _add_plot(sub: Any) -> None:
    p = _command(
        sub,
        "plot",
        "plot logs: P&D Fig. 2 style, or Tognon Fig. 6 style (overlaid) for /tognon logs",
        "groundstation plot logs/sim-20261213-154049.mcap --out fig2.png",
        cmd_plot,
    )
    p.add_argument("log", type=Path, nargs="+", help="one or more MCAP logs")
    p.add_argument("--out", type=Path, default=None, metavar="F", help="figure file (PNG, PDF)")


def _add_info(sub: Any) -> None:
    p = _command(
        sub,
        "info",
        "summarise a log: channels, config, events, tick latency",
        "groundstation info logs/sim-20261213-154049.mcap | head",
        cmd_info,
    )
    p.add_argument("log", type=Path, help="the MCAP log")


def _add_identify(sub: Any) -> None:
    p = _command(
        sub,
        "identify",
        "estimate thrust maps, bar mass, battery drain and mocap from flight logs "
        "(docs/identify.md): config value, estimate, 95%% interval, change",
        "groundstation identify logs/fly-20261215-101500.mcap --out patch.yaml\n"
        "groundstation sim --set vehicles.0.hover_throttle=0.5  # the keys of patch.yaml",
        cmd_identify,
    )
    p.add_argument("log", type=Path, nargs="+", help="flight, sim or sim --wire MCAP logs")
    p.add_argument(
        "--config", type=Path, default=None, metavar="F", help="compare with and patch this"
    )
    p.add_argument(
        "--out", type=Path, default=None, metavar="F", help="write the patch (YAML, --set keys)"
    )


def _add_bench(sub: Any) -> None:
    p = _command(
        sub,
        "bench",
        "measure the loop's speed on this machine",
        "groundstation bench --quick",
        cmd_bench,
    )
    _common(p)
    p.add_argument("--quick", action="store_true", help="fewer and shorter measurements")


def _add_configs(sub: Any) -> None:
    p = _command(
        sub,
        "configs",
        "list the packaged configs and missions, or copy one out to a file you own",
        "groundstation configs\ngroundstation configs copy paper_experiment.yaml arena/",
        cmd_configs,
    )
    actions = p.add_subparsers(dest="configs_action", metavar="{copy}")
    c = actions.add_parser(
        "copy",
        help="copy a packaged config (and the mission it names) to DEST",
        description="copy a packaged config (and the mission it names) to DEST",
        epilog="example:\n  groundstation configs copy tognon_table1.yaml arena/tognon.yaml",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    c.add_argument("name", help="a name `groundstation configs` lists")
    c.add_argument(
        "dest",
        help="a folder (existing, or ending in /), or the new file's path (never overwritten)",
    )


def _add_config(sub: Any) -> None:
    p = _command(
        sub,
        "config",
        "show the resolved config",
        "groundstation config show --config arena/paper_experiment.yaml "
        "--set controller.gains.ki_z=0.3",
        cmd_config,
    )
    actions = p.add_subparsers(dest="config_action", metavar="{show}", required=True)
    s = actions.add_parser(
        "show",
        help="print the resolved config as YAML, marking the values --set changed",
        description="print the resolved config as YAML, marking the values --set changed",
        epilog="example:\n  groundstation config show --set vehicles.1.sysid=3",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _common(s)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="groundstation",
        description="Ground station for two quadrotors carrying a bar on cables.",
        epilog="example:\n  groundstation sim --duration 30\n  groundstation sim --help",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--version", action="version", version=f"%(prog)s {groundstation.__version__}"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (
        _add_sim,
        _add_fly,
        _add_params,
        _add_check,
        _add_replay,
        _add_plot,
        _add_info,
        _add_identify,
        _add_bench,
        _add_configs,
        _add_config,
    ):
        add(sub)
    return parser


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


def _refusal(config: Config) -> str | None:
    """Why the gains must not fly, or None (groundstation check)."""
    if config.controller.type == "admittance":
        from groundstation.analysis.tognon import admittance_check_report

        _, ok = admittance_check_report(config)
        return None if ok else "desired load pose not stable (Tognon et al., Theorem 3)"
    from groundstation.analysis.check import refusal_for_config

    return refusal_for_config(config)


# --- the commands ---------------------------------------------------------------------------


def cmd_sim(args: argparse.Namespace) -> int:
    config, mission = _load(args)
    from groundstation.sim.rigid import format_summary, run_simulation

    refusal = _refusal(config)
    if refusal is not None and not args.allow_unstable:
        print(f"refused: {refusal} (use --allow-unstable to simulate anyway)", file=sys.stderr)
        return 1
    if args.wire:
        from groundstation.flight.command import run_wire_dry_run

        return run_wire_dry_run(config, mission, args)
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
    print(run_bench(config, mission, quick=args.quick))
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


# --- entry ----------------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code: int = args.handler(args)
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
