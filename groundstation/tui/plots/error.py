"""The tracking error plot: e_q = q_ref - q for x, y, z, in mm (the paper's error figure)."""

from __future__ import annotations

from textual_plotext import PlotextPlot

from groundstation.operator.protocol import Sample
from groundstation.tui.plots.window import window

COLORS = ("red", "green", "blue")


class ErrorPlot(PlotextPlot):
    """The reference minus the estimate per axis, in mm."""

    def on_mount(self) -> None:
        """Title the border."""
        super().on_mount()
        self.border_title = "Tracking error e = ref - q (mm)"

    def show(self, samples: list[Sample]) -> None:
        """Redraw from the plot samples (``(t, position, reference, u)``)."""
        shown = window(samples)
        plt = self.plt
        plt.clear_data()
        plt.xlabel("t (s)")
        for i, axis in enumerate("xyz"):
            t, e = [], []
            for time_s, position, reference, _ in shown:
                if position is None or reference is None:
                    continue
                if position[i] is None or reference[i] is None:
                    continue
                t.append(time_s)
                e.append(1e3 * (reference[i] - position[i]))
            if t:
                plt.plot(t, e, color=COLORS[i], label=f"e_{axis}", marker="braille")
        self.refresh()
