"""A modal question with a few keyed answers (arm? take off? quit while flying?)."""

from __future__ import annotations

from textual import events
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import Static


class ChoiceScreen(ModalScreen[str]):
    """Ask ``question``; dismissed with the value of the answer whose key was pressed.

    Parameters
    ----------
    question
        What is asked.
    answers
        ``(key, label, value)`` per answer; the first is also taken on Enter.
    cancel
        The value on Escape.
    """

    BINDINGS = [Binding("escape", "cancel", "Cancel", show=False)]

    def __init__(self, question: str, answers: list[tuple[str, str, str]], cancel: str) -> None:
        super().__init__()
        self.question = question
        self.answers = answers
        self.cancel = cancel

    def compose(self) -> ComposeResult:
        """The question and its answers."""
        keys = "   ".join(f"[b]{k}[/b] {label}" for k, label, _ in self.answers)
        with Vertical(id="choice"):
            yield Static(self.question, id="question")
            yield Static(f"{keys}   [b]esc[/b] cancel", id="answers")

    def on_key(self, event: events.Key) -> None:
        """Dismiss with the answer of the key pressed (Enter: the first)."""
        key = event.key
        if key == "enter":
            key = self.answers[0][0]
        for answer_key, _, value in self.answers:
            if key == answer_key:
                event.stop()
                self.dismiss(value)
                return

    def action_cancel(self) -> None:
        """Dismiss without an answer."""
        self.dismiss(self.cancel)
