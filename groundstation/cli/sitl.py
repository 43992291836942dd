"""``gs sitl``: run the bundled simulated vehicle (the options are :mod:`sitl.cli`'s own)."""

from __future__ import annotations

import argparse

from groundstation.errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    from sitl import cli  # the SITL's entry point; the station imports nothing else of it

    parser = sub.add_parser(
        "sitl", help="run the simulated PX4-like vehicle (MAVLink/UDP + emulated Qualisys)"
    )
    cli.add_arguments(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from sitl import cli
    from sitl.config import SitlConfigError

    try:
        return cli.run_from_args(args)
    except SitlConfigError as exc:
        raise UsageError(str(exc)) from None
