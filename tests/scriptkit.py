"""Starting a reproduction script as a user would: its own process, its own session."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def script_env(**extra: str) -> dict[str, str]:
    """This process's environment without ``MLFLOW_TRACKING_URI`` (a script then tracks in its
    default local store, inside the test's folder), plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"}
    return env | extra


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


def signal_when(
    proc: subprocess.Popen, ready: Callable[[], object], signum: int, timeout: float = 240
) -> tuple[str, str]:
    """Send ``signum`` to ``proc``'s process group (as a terminal sends Ctrl-C) once
    ``ready()`` is true, and wait for it to end; returns its stdout and stderr. The group
    is SIGKILLed if anything fails on the way."""
    try:
        deadline = time.monotonic() + timeout
        while not ready():
            assert proc.poll() is None, f"ended (exit {proc.returncode}) before it was ready"
            assert time.monotonic() < deadline, "timed out waiting for it to be ready"
            time.sleep(0.1)
        os.killpg(proc.pid, signum)
        return proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
