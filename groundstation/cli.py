"""`groundstation`: sim, check, fly, replay, plot, info, bench.

Every command takes ``--config F`` (default: the packaged paper experiment) and
``--set dotted.key=value`` overrides. A bad config prints one line naming the key and exits 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

from groundstation.config import Config, ConfigError, Mission, load_config, load_mission
from groundstation.logs.read import LogError

__all__ = ["build_parser", "main"]


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, default=None, help="setup file (YAML)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value, e.g. controller.gains.ki_z=0.3 (repeatable)",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="groundstation",
        description="Ground station for two quadrotors carrying a bar on cables.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("sim", help="dry-run a mission in simulation")
    _common(p)
    p.add_argument("--mission", type=Path, default=None)
    p.add_argument("--duration", type=float, default=None, help="s (default: the mission's)")
    p.add_argument("--log", type=Path, default=None, help="MCAP log path")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--allow-unstable", action="store_true", help="fly gains that fail check")
    p.add_argument("--wire", action="store_true", help="over loopback against python -m sitl")
    p.add_argument("--yes", action="store_true", help="answer the arming confirmation")

    p = sub.add_parser("fly", help="fly: pre-flight checks, arm, lift off, mission, land")
    _common(p)
    p.add_argument("--mission", type=Path, default=None)
    p.add_argument("--log", type=Path, default=None, help="MCAP log path")
    p.add_argument("--yes", action="store_true", help="answer the arming confirmation")
    p.add_argument("--duration", type=float, default=None, help="land after this many s")
    p.add_argument("--no-console", action="store_true", help="plain text, no key console")

    p = sub.add_parser("check", help="certify the gains (Pereira & Dimarogonas)")
    _common(p)
    p.add_argument("--json", action="store_true")
    p.add_argument("--monte-carlo", type=int, default=0, metavar="N")
    p.add_argument("--mission", type=Path, default=None)
    p.add_argument("--seed", type=int, default=None, help="Monte Carlo seed (sim.seed)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler")
    p.add_argument("--workers", type=int, default=None, help="local processes (default: CPUs)")
    p.add_argument("--mc-out", type=Path, default=None, metavar="F", help="per-run CSV")
    p.add_argument("--min-success", type=float, default=0.95, metavar="R")

    p = sub.add_parser("replay", help="recompute a log's commands")
    p.add_argument("log", type=Path)
    _common(p)
    p.add_argument("--out", type=Path, default=None)

    p = sub.add_parser(
        "plot",
        help="plot logs: P&D Fig. 2 style, or Tognon Fig. 6 style (overlaid) for /tognon logs",
    )
    p.add_argument("log", type=Path, nargs="+")
    p.add_argument("--out", type=Path, default=None)

    p = sub.add_parser("info", help="summarise a log")
    p.add_argument("log", type=Path)

    p = sub.add_parser("bench", help="measure the loop's speed on this machine")
    _common(p)
    p.add_argument("--quick", action="store_true")
    return parser


def _load(args: argparse.Namespace) -> tuple[Config, Mission]:
    overrides = list(args.overrides)
    if getattr(args, "seed", None) is not None:
        overrides.append(f"sim.seed={args.seed}")
    config = load_config(args.config, overrides)
    mission_file = getattr(args, "mission", None) or config.mission_path()
    return config, load_mission(mission_file)


def _default_log(prefix: str) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("logs") / f"{prefix}-{stamp}.mcap"


def cmd_sim(args: argparse.Namespace) -> int:
    config, mission = _load(args)
    from groundstation.sim.rigid import format_summary, run_simulation

    refusal = _refusal(config)
    if refusal is not None and not args.allow_unstable:
        print(f"refused: {refusal} (use --allow-unstable to simulate anyway)", file=sys.stderr)
        return 1
    if args.wire:
        from groundstation.flight.command import run_wire_dry_run

        args.no_console = getattr(args, "no_console", False)
        return run_wire_dry_run(config, mission, args)
    log = args.log or Path(config.recorder.directory) / _default_log("sim").name
    print(f"simulating {args.duration or mission.duration:.0f} s of the mission; log: {log}")
    result = run_simulation(config, mission, log_path=log, duration=args.duration)
    print(format_summary(result))
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from groundstation.analysis.check import run_check

    config, mission = _load(args)
    if config.controller.type == "admittance":
        from groundstation.analysis.tognon import admittance_check_report

        text, ok = admittance_check_report(config)
        print(text)
        return 0 if ok else 1
    text, code = run_check(config, json=args.json, mission=mission)
    if args.monte_carlo > 0:
        from groundstation.analysis.montecarlo import check_monte_carlo

        text, mc_code = check_monte_carlo(
            config, mission, text, args.monte_carlo, args.json, args.scheduler,
            args.workers, args.mc_out, args.min_success,
        )  # fmt: skip
        code = max(code, mc_code)
    print(text)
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

    return run(args)


def cmd_bench(args: argparse.Namespace) -> int:
    from groundstation.bench.measure import run_bench

    config, mission = _load(args)
    print(run_bench(config, mission, quick=args.quick))
    return 0


def cmd_fly(args: argparse.Namespace) -> int:
    from groundstation.flight.command import run_fly_command

    config, mission = _load(args)
    return run_fly_command(config, mission, args)


def _refusal(config: Config) -> str | None:
    """Why the gains must not fly, or None (groundstation check)."""
    if config.controller.type == "admittance":
        from groundstation.analysis.tognon import admittance_check_report

        _, ok = admittance_check_report(config)
        return None if ok else "desired load pose not stable (Tognon et al., Theorem 3)"
    from groundstation.analysis.check import refusal_for_config

    return refusal_for_config(config)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handlers = {
        "sim": cmd_sim,
        "fly": cmd_fly,
        "check": cmd_check,
        "replay": cmd_replay,
        "plot": cmd_plot,
        "info": cmd_info,
        "bench": cmd_bench,
    }
    try:
        return handlers[args.command](args)
    except ConfigError as exc:
        print(f"config error: {exc}", file=sys.stderr)
        return 2
    except LogError as exc:
        print(f"log error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
