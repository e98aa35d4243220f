"""A local ``mlflow server`` on 127.0.0.1, started and stopped by its caller: for the tests
that need a real server and for the documentation's screenshots (docs/mlflow.md)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


class ServerDidNotStart(RuntimeError):
    """The server exited, or did not answer ``/health`` in time; the message ends with the
    tail of its log."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def local_server(
    backend_store_uri: str,
    artifacts_destination: str | Path | None = None,
    log_path: str | Path | None = None,
    timeout_s: float = 180.0,
) -> Iterator[str]:
    """``mlflow server`` on ``backend_store_uri`` at 127.0.0.1 on a free port, one worker:
    yields its URL once ``/health`` answers 200, and stops it (its whole process group) on
    exit. ``log_path``: where its output goes (default: a temporary file)."""
    port = free_port()
    command = [
        sys.executable, "-m", "mlflow", "server",
        "--host", "127.0.0.1",
        "--port", str(port),
        "--workers", "1",
        "--backend-store-uri", backend_store_uri,
    ]  # fmt: skip
    if artifacts_destination is not None:
        command += ["--artifacts-destination", str(artifacts_destination)]
    log = open(log_path, "w+b") if log_path is not None else tempfile.TemporaryFile()  # noqa: SIM115
    proc = subprocess.Popen(
        command,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,  # its own process group: the server and its workers end together
    )
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                with urllib.request.urlopen(f"{url}/health", timeout=2) as answer:
                    if answer.status == 200:
                        break
            except OSError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                log.seek(0)
                tail = log.read()[-2000:].decode(errors="replace")
                raise ServerDidNotStart(f"mlflow server did not start: {tail}")
            time.sleep(0.5)
        yield url
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)  # uvicorn's graceful shutdown waits for idle keep-alives
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        log.close()
