"""``gs sitl``: run the bundled simulated vehicle (the options are :mod:`sitl.cli`'s own).

The SITL's options are parsed by the SITL's own parser when the command runs: ``gs``
builds every subcommand's parser, and importing the SITL for its option choices would
make every other command (each ``gs run``) pay for its modules. So ``gs sitl`` hands
everything after ``sitl`` over unparsed, and ``gs sitl --help`` is the SITL's help.
"""

from __future__ import annotations

import argparse

from groundstation.errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``gs sitl`` to the subcommands."""
    parser = sub.add_parser(
        "sitl",
        help="run the simulated PX4-like vehicle (MAVLink/UDP + emulated Qualisys)",
        description="gs sitl [OPTIONS]: python -m sitl's options (gs sitl --help lists them)",
        add_help=False,  # --help is the SITL's own
        prefix_chars="\0",  # no option of its own: every argument is the SITL's
    )
    parser.add_argument("options", nargs=argparse.REMAINDER, help="the SITL's options")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from sitl import cli  # the SITL's entry point; the station imports nothing else of it
    from sitl.config import SitlConfigError

    sitl_args = cli.build_parser(prog="gs sitl").parse_args(args.options)
    try:
        return cli.run_from_args(sitl_args)
    except SitlConfigError as exc:
        raise UsageError(str(exc)) from None
