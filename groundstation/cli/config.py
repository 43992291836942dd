"""``gs config``: print the commented default configuration, or check a file."""

from __future__ import annotations

import argparse

from groundstation.errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "config",
        help="print the default configuration or check a configuration file",
        description="Print the commented default TOML configuration (--print-default), "
        "or load FILE and report the first problem in it (--check FILE).",
    )
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--print-default", action="store_true", help="print the defaults")
    group.add_argument("--check", metavar="FILE", help="validate a configuration file")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from groundstation.config import ConfigError, default_config_text, load_config

    if args.print_default:
        print(default_config_text(), end="")
        return 0
    try:
        load_config(args.check)
    except ConfigError as exc:
        raise UsageError(str(exc)) from exc
    print(f"{args.check}: ok")
    return 0
