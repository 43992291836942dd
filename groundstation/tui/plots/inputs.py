"""The inputs plot: thrust T, roll and pitch against their limits (dashed)."""

from __future__ import annotations

from textual_plotext import PlotextPlot

from groundstation.operator.protocol import InputLimits, Sample
from groundstation.tui.plots.window import dashed, series, window


class InputsPlot(PlotextPlot):
    """T normalised by its maximum, roll and pitch by theirs; limits at +-1 dashed."""

    def on_mount(self) -> None:
        """Title the border."""
        super().on_mount()
        self.border_title = "Inputs / limit: T, roll, pitch"

    def show(self, samples: list[Sample], limits: InputLimits | None) -> None:
        """Redraw from the plot samples and the hello's ``limits`` (``None``: unknown)."""
        shown = window(samples)
        plt = self.plt
        plt.clear_data()
        plt.xlabel("t (s)")
        scales = (1.0, 1.0, 1.0)
        if limits is not None:
            scales = (
                limits.thrust_max_m_s2 or 1.0,
                limits.roll_max_rad or 1.0,
                limits.pitch_max_rad or 1.0,
            )
        for i, (name, color) in enumerate((("T", "red"), ("roll", "green"), ("pitch", "blue"))):
            t, u = series(shown, 3, i)
            if t:
                plt.plot(t, [v / scales[i] for v in u], color=color, label=name, marker="braille")
        if shown:
            t0, t1 = shown[0][0], shown[-1][0]
            dashed(plt, t0, t1, 1.0, "gray", "limit")
            dashed(plt, t0, t1, -1.0, "gray", None)
            dashed(plt, t0, t1, 0.0, "gray", None)  # T's lower limit
        plt.ylim(-1.1, 1.1)
        self.refresh()
