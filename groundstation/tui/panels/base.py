"""The base of the state panels: a bordered box of text lines built from a snapshot."""

from __future__ import annotations

from rich.text import Text
from textual.widgets import Static

from groundstation.operator.protocol import Hello, StateSnapshot

MISSING = "-"


def number(value: float | None, scale: float = 1.0, digits: int = 1, unit: str = "") -> str:
    """``value * scale`` with ``digits`` decimals and ``unit``, or ``-`` when missing."""
    if value is None:
        return MISSING
    return f"{value * scale:.{digits}f}{unit}"


def count(value: int | None) -> str:
    """A counter, or ``-`` when missing (not yet known, or not counted by the backend)."""
    return MISSING if value is None else str(value)


class Panel(Static):
    """A titled panel; subclasses turn a snapshot into its lines (:meth:`lines`)."""

    TITLE = ""

    def __init__(self, *, id: str | None = None) -> None:  # `id` is Textual's own keyword
        super().__init__(id=id)
        self.text = Text()
        """What the panel shows."""

    def on_mount(self) -> None:
        """Title the border and show the empty state."""
        self.border_title = self.TITLE
        self.show(None, None)

    def show(self, snapshot: StateSnapshot | None, hello: Hello | None) -> None:
        """Redraw from the latest snapshot and the server's hello (``None``: not yet)."""
        self.text = Text("\n").join(self.lines(snapshot, hello))
        self.update(self.text)

    def lines(self, snapshot: StateSnapshot | None, hello: Hello | None) -> list[Text]:
        """The panel's text lines (one :class:`~rich.text.Text` each)."""
        raise NotImplementedError

    @staticmethod
    def row(*pairs: tuple[str, str] | tuple[str, str, str]) -> Text:
        """A line of ``label value`` pairs; an optional third item is the value's style."""
        text = Text()
        for i, pair in enumerate(pairs):
            label, value, *style = pair
            if i:
                text.append("  ")
            if label:
                text.append(f"{label} ", style="dim")
            text.append(value, style=style[0] if style else "")
        return text
