"""``gs constraints``: Table II of the paper for the constraint sets we build (placeholder)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("constraints", help="compute the flat input constraint sets (Table II)")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    raise NotImplementedError
