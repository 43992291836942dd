"""Two trees side by side: a baseline revision's packages exported beside this tree, and
one child process timing a piece of code from either (``eval.py``, ``plant_step.py``).

The child runs ``code`` with the tree first on ``PYTHONPATH`` and prints a JSON report
as its last line, with ``package``: the path of the package it imported, checked to be
the tree's (a child that imported the installed tree instead would time the wrong code).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def export_tree(revision: str, into: Path, packages: tuple[str, ...]) -> None:
    """``packages`` of ``revision`` (``git archive``) under ``into``."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", "--format=tar", revision, *packages],
        check=True,
        capture_output=True,
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)


def child_report(tree: Path, code: str, *args: str) -> dict:
    """The JSON report of ``python -c code args`` run from ``tree`` (module docstring)."""
    out = subprocess.run(
        [sys.executable, "-c", code, *args],
        cwd=tree,
        env={**os.environ, "PYTHONPATH": str(tree)},
        check=True,
        capture_output=True,
        text=True,
    )
    report = json.loads(out.stdout.strip().splitlines()[-1])
    if not report["package"].startswith(str(tree)):
        raise RuntimeError(f"the child imported {report['package']}, not the tree {tree}")
    return report
