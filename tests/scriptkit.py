"""Starting a reproduction script as a user would: its own process, its own session."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def start_script(
    name: str, args: Sequence[str], cwd: Path, env: Mapping[str, str]
) -> subprocess.Popen:
    """``python reproduce/<name>.py ARGS`` in ``cwd``, with ``env`` and a headless matplotlib.

    The script gets its own process group, so signals reach it as from a terminal, and a
    test can kill the whole group.
    """
    return subprocess.Popen(
        [sys.executable, str(REPO / "reproduce" / f"{name}.py"), *args],
        cwd=cwd,
        env={**env, "MPLBACKEND": "Agg"},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def finish(proc: subprocess.Popen, timeout: float = 300) -> tuple[str, str]:
    """Wait for ``proc``; assert it succeeded and return its stdout and stderr."""
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err
    return out, err
