"""Top-down matplotlib plot of a world with a trajectory and crash marks (after a run)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .worlds import World

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["plot_trajectory"]


def plot_trajectory(
    world: World,
    poses: Sequence[Sequence[float]] | np.ndarray,
    crashes_xy: Sequence[Sequence[float]] | np.ndarray | None = None,
    ax: Axes | None = None,
    path: str | Path | None = None,
) -> Axes:
    """Draw ``world`` (walls, boxes), the path through ``poses`` ((n, 2+) x, y[, yaw] in m),
    the start (circle) and end (triangle), and ``crashes_xy`` as red crosses.

    Draws into ``ax`` (a new figure if None); saves to ``path`` if given. Returns the axes.
    """
    if ax is None:
        from matplotlib.figure import Figure

        # a bare Figure (Agg canvas), not pyplot: no GUI backend, nothing left open globally
        ax = Figure(figsize=(8, 8 * _aspect(world))).add_subplot()
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Polygon

    xy = np.asarray(poses, np.float64)
    if xy.ndim != 2 or xy.shape[1] < 2:
        raise ValueError(f"poses has shape {xy.shape}; expected (n, 2) or (n, 3)")
    # the walls as one artist: a map file has hundreds, and a Line2D each cost ~0.35 ms
    walls = [[(w.x1, w.y1), (w.x2, w.y2)] for w in world.walls]
    ax.add_collection(
        LineCollection(walls, colors="0.2", linewidths=2, capstyle="butt", zorder=2)
    )  # zorder of a line (a collection's is 1): drawn over the boxes, as before
    ax.autoscale_view()
    for b in world.boxes:
        ax.add_patch(Polygon(b.corners(), closed=True, fc="0.55", ec="0.2"))
    if len(xy):
        ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=1, label="trajectory")
        ax.plot(xy[0, 0], xy[0, 1], "o", color="tab:green", label="start")
        end_marker = (3, 0, math.degrees(xy[-1, 2]) - 90) if xy.shape[1] > 2 else "^"
        ax.plot(xy[-1, 0], xy[-1, 1], marker=end_marker, ms=10, color="tab:orange", label="end")
    if crashes_xy is not None and len(crashes_xy):
        c = np.asarray(crashes_xy, np.float64).reshape(-1, 2)
        ax.plot(c[:, 0], c[:, 1], "x", color="red", ms=8, mew=2, label=f"crash ({len(c)})")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(world.name)
    ax.legend(loc="upper right", fontsize="small")
    if path is not None:
        ax.figure.savefig(path, dpi=120, bbox_inches="tight")
    return ax


def _aspect(world: World) -> float:
    xmin, ymin, xmax, ymax = world.bounds
    return max(0.3, min(2.0, (ymax - ymin) / max(xmax - xmin, 1e-9)))
