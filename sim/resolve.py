"""The world resolver: a ``WanderConfig.world`` string → a :class:`World`.

Above :mod:`sim.worlds` (the World types, the built-in office), :mod:`sim.mapfile` (the
``.map`` reader, which builds Worlds) and :mod:`sim.officegen` (the generated offices), so that
none of them imports another.
"""

from __future__ import annotations

from pathlib import Path

from .mapfile import load_map
from .officegen import OfficeSpec, generate_office
from .worlds import World, office_world

__all__ = ["resolve_world"]


def resolve_world(spec: str) -> World:
    """``"office"`` → the built-in office; ``"gen:SEED"`` or ``"gen:SEED:clutter=C"`` → a
    generated office (:mod:`sim.officegen`); anything else is a path to a MobileRobots ``.map``.
    """
    if spec == "office":
        return office_world()
    if OfficeSpec.is_spec(spec):
        office = OfficeSpec.parse(spec)
        return generate_office(office.seed, office.clutter)
    path = Path(spec)
    if path.suffix.lower() != ".map":
        raise ValueError(f"world={spec!r}; expected 'office', gen:SEED or a path to a .map file")
    if not path.is_file():
        raise ValueError(f"world={spec!r}: no such .map file")
    return load_map(path).to_world()
