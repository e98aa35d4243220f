"""Top-down matplotlib plots: a world and its start pose, or a run's trajectory and crashes.

python -m sim.plot --world gen:3 --out world3.png   # any world spec: office, gen:..., .map
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .worlds import World

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["plot_trajectory", "plot_world"]


def _axes(world: World, ax: Axes | None) -> Axes:
    if ax is not None:
        return ax
    from matplotlib.figure import Figure

    # a bare Figure (Agg canvas), not pyplot: no GUI backend, nothing left open globally
    return Figure(figsize=(8, 8 * _aspect(world))).add_subplot()


def _draw_world(world: World, ax: Axes) -> None:
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Polygon

    # the walls as one artist: a map file has hundreds, and a Line2D each cost ~0.35 ms
    walls = [[(w.x1, w.y1), (w.x2, w.y2)] for w in world.walls]
    ax.add_collection(
        LineCollection(walls, colors="0.2", linewidths=2, capstyle="butt", zorder=2)
    )  # zorder of a line (a collection's is 1): drawn over the boxes, as before
    ax.autoscale_view()
    for b in world.boxes:
        ax.add_patch(Polygon(b.corners(), closed=True, fc="0.55", ec="0.2"))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(world.name)


def _save(ax: Axes, path: str | Path | None) -> None:
    if path is not None:
        ax.figure.savefig(path, dpi=120, bbox_inches="tight")


def plot_world(world: World, ax: Axes | None = None, path: str | Path | None = None) -> Axes:
    """Draw ``world``'s walls and obstacles and its start pose (an arrow, 0.6 m long, from
    the robot's centre along its heading).

    Draws into ``ax`` (a new figure if None); saves to ``path`` if given. Returns the axes.
    """
    ax = _axes(world, ax)
    _draw_world(world, ax)
    x, y, yaw = world.start_pose
    ax.plot(x, y, "o", color="tab:green", label="start")
    ax.arrow(x, y, 0.6 * math.cos(yaw), 0.6 * math.sin(yaw), width=0.08, color="tab:green")
    ax.legend(loc="upper right", fontsize="small")
    _save(ax, path)
    return ax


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
    xy = np.asarray(poses, np.float64)
    if xy.ndim != 2 or xy.shape[1] < 2:
        raise ValueError(f"poses has shape {xy.shape}; expected (n, 2) or (n, 3)")
    ax = _axes(world, ax)
    _draw_world(world, ax)
    if len(xy):
        ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=1, label="trajectory")
        ax.plot(xy[0, 0], xy[0, 1], "o", color="tab:green", label="start")
        end_marker = (3, 0, math.degrees(xy[-1, 2]) - 90) if xy.shape[1] > 2 else "^"
        ax.plot(xy[-1, 0], xy[-1, 1], marker=end_marker, ms=10, color="tab:orange", label="end")
    if crashes_xy is not None and len(crashes_xy):
        c = np.asarray(crashes_xy, np.float64).reshape(-1, 2)
        ax.plot(c[:, 0], c[:, 1], "x", color="red", ms=8, mew=2, label=f"crash ({len(c)})")
    ax.legend(loc="upper right", fontsize="small")
    _save(ax, path)
    return ax


def _aspect(world: World) -> float:
    xmin, ymin, xmax, ymax = world.bounds
    return max(0.3, min(2.0, (ymax - ymin) / max(xmax - xmin, 1e-9)))


def main(argv: Sequence[str] | None = None) -> None:
    """Draw a world (its walls, obstacles and start pose) to an image file."""
    ap = argparse.ArgumentParser(prog="python -m sim.plot", description=main.__doc__)
    ap.add_argument("--world", required=True, help="'office', gen:SEED[:clutter=C] or a .map path")
    ap.add_argument("--out", required=True, help="image file to write (e.g. world.png)")
    args = ap.parse_args(argv)
    from .resolve import resolve_world

    try:
        world = resolve_world(args.world)
    except ValueError as exc:
        ap.error(" ".join(str(exc).split()))
    plot_world(world, path=args.out)
    print(f"{world.name}: {len(world.walls)} walls, {len(world.boxes)} obstacles -> {args.out}")


if __name__ == "__main__":
    main()
