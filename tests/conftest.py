"""Fixtures shared by test modules: a real ``mlflow server`` on 127.0.0.1."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import urllib.request

import pytest
from raycluster import free_port

# Ray (tests/test_reproduce_ray.py) on Linux replaces a loopback node address by the machine's
# own; this switch (read when ray is imported) keeps a test's local instance, its GCS, raylet
# and workers on 127.0.0.1. Subprocesses inherit it.
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")


@pytest.fixture(scope="session")
def server(tmp_path_factory):
    """A real ``mlflow server`` (sqlite backend, local artifact store) for the whole session:
    ``(url, its folder)``. Each test module logs into experiments of its own names."""
    tmp = tmp_path_factory.mktemp("mlflow_server")
    port = free_port()
    log = open(tmp / "server.log", "w")  # noqa: SIM115 - closed below
    proc = subprocess.Popen(
        [
            sys.executable, "-m", "mlflow", "server",
            "--host", "127.0.0.1",
            "--port", str(port),
            "--workers", "1",
            "--backend-store-uri", f"sqlite:///{tmp / 'db'}",
            "--artifacts-destination", str(tmp / "art"),
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,  # its own process group: the server and its workers end together
    )  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 180
        while True:
            try:
                with urllib.request.urlopen(f"{url}/health", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"mlflow server did not start: {(tmp / 'server.log').read_text()}")
            time.sleep(0.5)
        yield url, tmp
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=5)  # uvicorn's graceful shutdown waits for idle keep-alives
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        log.close()
