"""The position plot: x, y, z of the estimate against the reference."""

from __future__ import annotations

from textual_plotext import PlotextPlot

from groundstation.operator.protocol import Sample
from groundstation.tui.plots.window import series, window

COLORS = ("red", "green", "blue")


class PositionPlot(PlotextPlot):
    """x, y, z (solid) against their reference (dotted markers), in m."""

    def on_mount(self) -> None:
        """Title the border and the axes."""
        super().on_mount()
        self.border_title = "Position vs reference (m)"

    def show(self, samples: list[Sample]) -> None:
        """Redraw from the plot samples (``(t, position, reference, u)``)."""
        shown = window(samples)
        plt = self.plt
        plt.clear_data()
        plt.xlabel("t (s)")
        for i, axis in enumerate("xyz"):
            t, p = series(shown, 1, i)
            if t:
                plt.plot(t, p, color=COLORS[i], label=axis, marker="braille")
            t, r = series(shown, 2, i)
            if t:
                plt.plot(t, r, color=COLORS[i], marker="dot", label=f"{axis} ref")
        self.refresh()
