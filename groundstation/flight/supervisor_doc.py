"""The supervisor's rule tables as reStructuredText, as its module docstring shows them.

:func:`render_tables` is the one way the tables of
:mod:`groundstation.flight.supervisor_rules` become text; a test asserts that the
supervisor's docstring holds exactly that text, so the documentation cannot drift from
the code. After a change to a table, paste the new output into the docstring
(``python -m groundstation.flight.supervisor_doc`` prints it).
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence

from groundstation.flight.safety import AIRBORNE, CONNECTED, Phase
from groundstation.flight.supervisor_rules import (
    ADOPTIONS,
    ALL_COMMANDS,
    COMMANDS,
    FAILSAFES,
    REFUSALS,
)


def _phase_names(phases: frozenset[Phase]) -> str:
    if phases == CONNECTED:
        return "connected"
    if phases == AIRBORNE:
        return "airborne"
    return ", ".join(p.value for p in Phase if p in phases)


def render_tables() -> tuple[str, str, str, str]:
    """The failsafe, command, refusal and adoption tables as reStructuredText."""
    failsafes = _rst_table(
        ("trigger", "watched", "fires when", "response"),
        [(f.trigger, f.scope.value, f.when, f.response.value) for f in FAILSAFES],
        (23, 18, 26, 26),
    )
    commands = _rst_table(
        ("command", "in phases", "flown by", "needs", "leads to", "action", "reply"),
        [
            (
                ("``" + r.command.value + "``") + (" (first)" if r.first else ""),
                _phase_names(r.phases),
                r.control.value,
                ", ".join(n.name for n in r.needs) or "-",
                r.to.value,
                r.action.value,
                r.reply,
            )
            for r in COMMANDS
        ],
        (16, 14, 8, 14, 9, 14, 18),
    )
    refusals = _rst_table(
        ("commands", "in phases", "reply"),
        [
            (
                "any" if r.commands == ALL_COMMANDS else ", ".join(c.value for c in r.commands),
                _phase_names(r.phases),
                r.reply,
            )
            for r in REFUSALS
        ],
        (10, 14, 44),
    )
    adoptions = _rst_table(
        ("flying", "in modes", "phase", "flown by", "action", "reason (after the mode)"),
        [
            (
                "yes" if r.flying else "no",
                ", ".join(sorted(m.value for m in r.modes)) or "any",
                r.phase.value,
                "vehicle" if r.vehicle_in_control else "station",
                r.action.value,
                r.reason,
            )
            for r in ADOPTIONS
        ],
        (6, 9, 8, 8, 6, 40),
    )
    return failsafes, commands, refusals, adoptions


def _rst_table(headers: Sequence[str], rows: Sequence[Sequence[str]], widths: Sequence[int]) -> str:
    """A reST simple table; cells wrap within their column (continuation lines)."""
    widths = [max(w, len(h)) for w, h in zip(widths, headers, strict=True)]
    rule = " ".join("=" * w for w in widths)

    def lines(cells: Sequence[str]) -> list[str]:
        wrapped = [textwrap.wrap(c, w) or [""] for c, w in zip(cells, widths, strict=True)]
        height = max(len(w) for w in wrapped)
        return [
            " ".join(
                (col[i] if i < len(col) else "").ljust(w)
                for col, w in zip(wrapped, widths, strict=True)
            ).rstrip()
            for i in range(height)
        ]

    body = [line for row in rows for line in lines(row)]
    return "\n".join([rule, *lines(headers), rule, *body, rule])


__all__ = ["render_tables"]

if __name__ == "__main__":
    print(*render_tables(), sep="\n\n")
