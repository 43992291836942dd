"""``gs tui``: the operator's terminal UI, a client of a runtime's control socket."""

from __future__ import annotations

import argparse
import sys

from groundstation.errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "tui",
        help="the operator's terminal UI: watch and command a flight (gs run's socket)",
        description=(
            "One screen: link, mocap, controller, flight, plots, the supervisor's events; "
            "commands on keys (footer). With --sitl it starts 'gs run --sitl --manual' as a "
            "child process and attaches; with --attach PATH it attaches to a running "
            "'gs run' (its control socket). The UI is a process of its own: closing it "
            "never touches the flight; quitting while flying asks, and lands first. "
            "Attached to a fleet (gs run --fleet ... --control-socket PATH): a fleet table, "
            "one row per vehicle; the panels show the selected one (arrow keys, click); "
            "commands go to it, or with g to all (each asked first); k is the fleet's "
            "e-stop: every vehicle killed at once, without a question."
        ),
    )
    parser.add_argument("--sitl", action="store_true", help="start a SITL runtime and attach")
    parser.add_argument("--attach", metavar="PATH", help="a running gs run's control socket")
    parser.add_argument("--lockstep", action="store_true", help="with --sitl: lockstep SITL")
    parser.add_argument("--config", metavar="FILE", help="with --sitl: TOML configuration")
    parser.add_argument("--ref", help="with --sitl: reference, ref1..ref4 or a way-point file")
    parser.add_argument(
        "--vehicle",
        choices=("px4", "crazyflie"),
        help="with --sitl: the simulated vehicle, as gs run's (crazyflie: a Crazyflie 2.1 "
        "flown through cflib)",
    )
    parser.add_argument("--log-dir", help="with --sitl: where the flight is recorded")
    parser.add_argument(
        "--sitl-option",
        action="append",
        default=[],
        metavar="OPT",
        help="with --sitl: extra option for the SITL (as gs run's)",
    )
    parser.set_defaults(handler=run)


def runtime_options(args: argparse.Namespace) -> list[str]:
    """The ``gs run`` options of the runtime child for ``gs tui --sitl``'s own."""
    options = ["--lockstep"] if args.lockstep else []
    for flag, value in (
        ("--config", args.config),
        ("--ref", args.ref),
        ("--vehicle", args.vehicle),
        ("--log-dir", args.log_dir),
    ):
        if value:
            options += [flag, value]
    return options + [f"--sitl-option={o}" for o in args.sitl_option]


def run(args: argparse.Namespace) -> int:
    if args.sitl == bool(args.attach):
        raise UsageError("give one of --sitl (start a runtime) or --attach PATH")
    if args.attach and (
        args.lockstep or args.config or args.ref or args.vehicle or args.log_dir or args.sitl_option
    ):
        raise UsageError(
            "--lockstep, --config, --ref, --vehicle, --log-dir, --sitl-option: --sitl only"
        )
    from groundstation.tui.app import GroundStationApp

    options = runtime_options(args)
    app = GroundStationApp(attach=args.attach, sitl=args.sitl, runtime_options=options)
    try:
        app.run()
    finally:
        note = app.shutdown()
        if note:
            print(note, file=sys.stderr)
    return 0
