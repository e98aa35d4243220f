"""The experiment layer: the closed loop, baselines, Table 1 and Figures 5-6, MLflow tracking.

Joins :mod:`growsnn_torch` (the network) and :mod:`sim` (the world); owns tracking. Scripts:
``python reproduce/table1.py``, ``reproduce/fig5.py``, ``reproduce/fig6.py``; see
docs/reproduce.md.
"""

import os as _os
import sys as _sys


def _import_pybullet_quietly() -> None:
    """pybullet prints a "build time" banner on stderr when imported; a script's stderr is
    kept for its own messages (a bad flag is ONE line), so the banner goes to /dev/null."""
    if "pybullet" in _sys.modules:
        return
    try:
        saved = _os.dup(2)
    except OSError:  # no stderr descriptor at all
        return
    devnull = _os.open(_os.devnull, _os.O_WRONLY)
    try:
        _sys.stderr.flush()
        _os.dup2(devnull, 2)
        import pybullet  # noqa: F401
    finally:
        _os.dup2(saved, 2)
        _os.close(saved)
        _os.close(devnull)


_import_pybullet_quietly()
