"""The world resolver: a ``WanderConfig.world`` string → a :class:`World`.

Above both :mod:`sim.worlds` (the World types, the built-in office) and :mod:`sim.mapfile`
(the ``.map`` reader, which builds Worlds), so that neither imports the other.
"""

from __future__ import annotations

from pathlib import Path

from .mapfile import load_map
from .worlds import World, office_world

__all__ = ["resolve_world"]


def resolve_world(spec: str) -> World:
    """``"office"`` → the built-in office; anything else is a path to a MobileRobots ``.map``."""
    if spec == "office":
        return office_world()
    path = Path(spec)
    if path.suffix.lower() != ".map":
        raise ValueError(f"world={spec!r}; expected 'office' or a path to a .map file")
    if not path.is_file():
        raise ValueError(f"world={spec!r}: no such .map file")
    return load_map(path).to_world()
