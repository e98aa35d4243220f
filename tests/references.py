"""The stored statistics in reproduce/reference/, as the regression tests read them."""

from __future__ import annotations

import json
from pathlib import Path

REFERENCE = Path(__file__).resolve().parent.parent / "reproduce" / "reference"


def load_reference(name: str) -> dict:
    """The stored document ``name``; a missing file fails with how to regenerate it."""
    path = REFERENCE / name
    assert path.is_file(), f"{path} is missing: regenerate it (reproduce/reference/README.md)"
    return json.loads(path.read_text(encoding="utf-8"))
