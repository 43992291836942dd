"""The paper's "Approximated constraint sets" figure: S_v, V-tilde, P_v, B_v and ours."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 -- after matplotlib.use("Agg")
import numpy as np  # noqa: E402 -- after matplotlib.use("Agg")
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402 -- after matplotlib.use("Agg")
from scipy.spatial import ConvexHull  # noqa: E402 -- after matplotlib.use("Agg")

from controllers.limits import InputLimits  # noqa: E402 -- after matplotlib.use("Agg")
from controllers.polytope import Polytope  # noqa: E402 -- after matplotlib.use("Agg")

_STYLE = {
    "sv": ("tab:blue", 0.35, "$S_v$ (Algorithm 1)"),
    "pv": ("tab:red", 0.7, "$P_v$"),
    "bv": ("tab:green", 0.6, "$B_v$"),
    "inscribed": ("tab:orange", 0.15, "inscribed (ours)"),
}


def plot_constraint_sets(sets: dict[str, Polytope], limits: InputLimits, path: Path) -> None:
    """Write a 3-D figure of the world-frame sets inside the wireframe of V-tilde."""
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    _draw_v_tilde(ax, limits)
    handles = []
    for name, poly in sets.items():
        if name not in _STYLE:
            continue  # the yaw-frame set lives in other coordinates
        color, alpha, label = _STYLE[name]
        hull = ConvexHull(poly.vertices)
        faces = Poly3DCollection(
            poly.vertices[hull.simplices], facecolor=color, edgecolor="none", alpha=alpha
        )
        ax.add_collection3d(faces)
        handles.append(plt.Rectangle((0, 0), 1, 1, color=color, alpha=0.6, label=label))
    reach = limits.thrust_max * math.sin(limits.tilt_max_rad) * 1.1
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_zlim(-limits.g, limits.thrust_max - limits.g)
    ax.set_box_aspect((1, 1, 2))
    ax.set_xlabel("$v_1$ (m/s$^2$)")
    ax.set_ylabel("$v_2$ (m/s$^2$)")
    ax.set_zlabel("$v_3$ (m/s$^2$)")
    ax.set_title("Approximated constraint sets for the new input $v$")
    handles.append(plt.Line2D([], [], color="0.4", lw=0.6, label=r"$\partial\tilde{V}$"))
    ax.legend(handles=handles, loc="upper left", fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)


def _draw_v_tilde(ax: plt.Axes, limits: InputLimits) -> None:
    eps = limits.tilt_max_rad
    az = np.linspace(0.0, 2.0 * math.pi, 49)
    apex_z = -limits.g
    for a in az[::4]:
        r = np.linspace(0.0, limits.thrust_max, 2)
        ax.plot(
            r * math.sin(eps) * math.cos(a),
            r * math.sin(eps) * math.sin(a),
            apex_z + r * math.cos(eps),
            color="0.4",
            lw=0.6,
        )
    for polar in np.linspace(0.0, eps, 4)[1:]:
        ax.plot(
            limits.thrust_max * math.sin(polar) * np.cos(az),
            limits.thrust_max * math.sin(polar) * np.sin(az),
            np.full_like(az, apex_z + limits.thrust_max * math.cos(polar)),
            color="0.4",
            lw=0.6,
        )
