"""Fixtures shared by test modules: a real ``mlflow server`` on 127.0.0.1."""

from __future__ import annotations

import os

import pytest

from reproduce.mlflow_server import ServerDidNotStart, local_server

# Ray (tests/test_reproduce_ray.py) on Linux replaces a loopback node address by the machine's
# own; this switch (read when ray is imported) keeps a test's local instance, its GCS, raylet
# and workers on 127.0.0.1. Subprocesses inherit it.
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")


@pytest.fixture(scope="session")
def server(tmp_path_factory):
    """A real ``mlflow server`` (sqlite backend, local artifact store) for the whole session:
    ``(url, its folder)``. Each test module logs into experiments of its own names."""
    tmp = tmp_path_factory.mktemp("mlflow_server")
    try:
        with local_server(
            f"sqlite:///{tmp / 'db'}", tmp / "art", log_path=tmp / "server.log"
        ) as url:
            yield url, tmp
    except ServerDidNotStart as exc:
        pytest.fail(str(exc))
