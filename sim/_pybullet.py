"""pybullet, imported without its "build time" banner on stderr.

pybullet prints the banner from C when it is imported; the scripts built on this package keep
stderr for their own messages (a bad flag is ONE line), so the banner goes to /dev/null.
"""

from __future__ import annotations

import os
import sys
from types import ModuleType


def import_pybullet_quietly() -> ModuleType:
    """The pybullet module, its import-time banner sent to /dev/null."""
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    try:
        saved = os.dup(2)
    except OSError:  # no stderr descriptor at all
        import pybullet

        return pybullet
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        sys.stderr.flush()
        os.dup2(devnull, 2)
        import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    return pybullet
