"""The command line of `groundstation`: every command's options, its help, and an example
at the end of its ``--help`` (one ``_add_<name>`` per command; `groundstation.cli` runs
them). Every command that loads a config takes ``--config F`` (a path; the packaged ones are
listed by ``groundstation configs``) and ``--set dotted.key=value``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import groundstation
from groundstation.logs.live import LiveEndpoint, parse_live

__all__ = ["COMMANDS", "build_parser"]


def _command(sub: Any, name: str, help: str, example: str) -> argparse.ArgumentParser:
    """A subcommand whose --help ends with `example` (lines of shell)."""
    p: argparse.ArgumentParser = sub.add_parser(
        name,
        help=help,
        description=help,
        epilog="example:\n" + "\n".join(f"  {line}" for line in example.splitlines()),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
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


def _forward_options(p: argparse.ArgumentParser, note: str = "") -> None:
    p.add_argument(
        "--forward",
        action="append",
        default=[],
        metavar="VEHICLE=udpout:HOST:PORT",
        help="relay VEHICLE's MAVLink to a second ground station (QGroundControl, Mission "
        "Planner) as MAVProxy's --out; udpin:HOST:PORT listens instead; repeatable, one or "
        "more per vehicle" + note + ". What the station sends back passes only if it reads "
        "(heartbeats, parameter and mission reads, stream requests)",
    )
    p.add_argument(
        "--forward-allow",
        action="append",
        default=[],
        metavar="NAME",
        help="let a second station's NAME through anyway: a message (PARAM_SET, SET_MODE, "
        "RC_CHANNELS_OVERRIDE) or a command (MAV_CMD_COMPONENT_ARM_DISARM); repeatable; "
        "never allowed by default",
    )


def _add_sim(sub: Any) -> None:
    p = _command(
        sub,
        "sim",
        "dry-run a mission in simulation (fast, or over the wire with --wire)",
        "groundstation sim --duration 30 --seed 1\n"
        "groundstation sim --wire --yes --duration 20 --live 8765\n"
        "groundstation sim --wire --yes --forward uav1=udpout:127.0.0.1:14550",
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
    p.add_argument(
        "--firmware",
        type=Path,
        default=None,
        metavar="PATH",
        help="with --wire: ArduPilot's own arducopter SITL binary at PATH flies the world, "
        "one process per vehicle (docs/firmware-in-the-loop.md)",
    )
    p.add_argument("--yes", action="store_true", help="answer the arming confirmation")
    p.add_argument(
        "--no-console", action="store_true", help="with --wire: plain text, no key console"
    )
    _forward_options(p, " (with --wire)")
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
    )
    _common(p)
    _mission(p)
    p.add_argument(
        "--log", type=Path, default=None, metavar="F", help="MCAP log path (never overwritten)"
    )
    p.add_argument("--yes", action="store_true", help="answer the arming confirmation")
    p.add_argument("--duration", type=float, default=None, help="land after this many s")
    p.add_argument("--no-console", action="store_true", help="plain text, no key console")
    _forward_options(p)
    _live_option(p)


def _add_params(sub: Any) -> None:
    p = _command(
        sub,
        "params",
        "pull the vehicles' ArduCopter parameters, diff them with the config, save .param, "
        "set the config's values (--apply)",
        "groundstation params --config arena/paper_experiment.yaml --vehicle uav1 --write params/\n"
        "groundstation params --config arena/paper_experiment.yaml --apply",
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
    )
    p.add_argument("log", type=Path, nargs="+", help="one or more MCAP logs")
    p.add_argument("--out", type=Path, default=None, metavar="F", help="figure file (PNG, PDF)")


def _add_info(sub: Any) -> None:
    p = _command(
        sub,
        "info",
        "summarise a log: channels, config, events, tick latency",
        "groundstation info logs/sim-20261213-154049.mcap | head",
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
    )
    _common(p)
    p.add_argument("--quick", action="store_true", help="fewer and shorter measurements")
    p.add_argument(
        "--firmware",
        type=Path,
        default=None,
        metavar="PATH",
        help="also measure the firmware world with two ArduPilot arducopter SITL processes",
    )


def _add_configs(sub: Any) -> None:
    p = _command(
        sub,
        "configs",
        "list the packaged configs and missions, or copy one out to a file you own",
        "groundstation configs\ngroundstation configs copy paper_experiment.yaml arena/",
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
    """The parser of every command; `args.command` names the one given."""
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
    for add in _ADDERS:
        add(sub)
    return parser


_ADDERS = (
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
)
COMMANDS = tuple(add.__name__.removeprefix("_add_") for add in _ADDERS)
"""The commands' names, in the order of the top-level help."""
