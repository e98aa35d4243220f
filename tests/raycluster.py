"""A real multi-node Ray cluster on this machine, on 127.0.0.1 only, for fault tests.

A head started with ``ray start --head`` and worker nodes started with ``ray start --address``,
each a separate set of processes with its own ``--temp-dir``, its own ports (all picked free
here) and its own CPUs, as on separate machines. Every node is started as ``ray start
--block`` in a new session, so that all its processes (GCS, raylet, agents, and the workers
it spawns, each in a process group of its own) share one session id: :meth:`RayNode.stop`
ends exactly that session. ``ray stop`` is never used: it stops every Ray process of the
machine, other users' included.

Loopback. On Linux, ``ray start --node-ip-address 127.0.0.1`` replaces the loopback address
by the machine's own, unless ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` (tests/conftest.py sets
it), which keeps every process on 127.0.0.1 but also makes ``ray start --address`` refuse to
join a cluster ("Multi-node Ray clusters are not supported"). A worker node is therefore
started through this file (``python tests/raycluster.py start --address ...``): Ray's own
``ray start``, with that refusal lifted and the loopback address kept, in that process only.
The head is a plain ``ray start --head`` (:data:`RAY`).

Authentication: every node and driver gets the same random ``RAY_AUTH_TOKEN`` in its
environment (:attr:`RayCluster.env`); nothing is written to ``~/.ray``.
"""

from __future__ import annotations

import contextlib
import ipaddress
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

READY = "Ray runtime started."
#: The ``ray`` command of this interpreter (no PATH needed).
RAY = [sys.executable, "-m", "ray.scripts.scripts"]


_HANDED_OUT: set[int] = set()


def free_port() -> int:
    """A free port on 127.0.0.1 that this process has not handed out before.

    The kernel may give a just-closed port again, and the nodes' ports are all picked before
    any node binds them: without the memory of earlier picks two components of one node can
    get the same port, and Ray refuses to start ("used by other components").
    """
    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port not in _HANDED_OUT:
            _HANDED_OUT.add(port)
            return port


def session(sid: int) -> list[int]:
    """Live (non-zombie) processes of session ``sid``."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            state, _ppid, _pgrp, session = stat.read_text().rsplit(")", 1)[1].split()[:4]
        except (OSError, ValueError):
            continue
        if state != "Z" and int(session) == sid:
            out.append(int(stat.parent.name))
    return out


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _listen_address(hex_addr: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address:
    """An address of /proc/net/tcp{,6} (32-bit words in host byte order)."""
    raw = bytes.fromhex(hex_addr)
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
    if len(words) == 4:
        return ipaddress.IPv4Address(words)
    v6 = ipaddress.IPv6Address(words)
    return v6.ipv4_mapped or v6


def listening(pids: list[int]) -> set[tuple[str, int]]:
    """(address, port) of every TCP socket in LISTEN state that one of ``pids`` holds."""
    inodes = set()
    for pid in pids:
        for fd in Path(f"/proc/{pid}/fd").glob("*"):
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[len("socket:[") : -1])
    out = set()
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] == "0A" and cols[9] in inodes:  # 0A: LISTEN
                addr, port = cols[1].split(":")
                out.add((str(_listen_address(addr)), int(port, 16)))
    return out


class RayNode:
    """One ``ray start --block`` and everything it started (one session)."""

    def __init__(self, name: str, args: list[str], folder: Path, env: dict[str, str]) -> None:
        self.name = name
        self.folder = folder
        self.tmp = folder / "tmp"
        """The node's TMPDIR, as if on its own machine: where its tasks' temporary folders go."""
        self.tmp.mkdir(parents=True)
        # Ray's socket paths (under the temp dir) must stay below 108 bytes: a short folder
        self.temp_dir = Path(tempfile.mkdtemp(prefix=f"ray-{name}-"))
        self.log_path = folder / "start.log"
        self.node_manager_port = free_port()
        ports = {
            "--node-manager-port": self.node_manager_port,
            "--object-manager-port": free_port(),
            "--dashboard-agent-listen-port": free_port(),
            "--dashboard-agent-grpc-port": free_port(),
            "--runtime-env-agent-port": free_port(),
            "--metrics-export-port": free_port(),
        }
        cmd = [*args, "--block", "--node-ip-address", "127.0.0.1"]
        cmd += ["--temp-dir", str(self.temp_dir), "--disable-usage-stats"]
        for flag, port in ports.items():
            cmd += [flag, str(port)]
        with self.log_path.open("w") as log:
            self.proc = subprocess.Popen(
                cmd,
                stdout=log,
                stderr=subprocess.STDOUT,
                env={**env, "TMPDIR": str(self.tmp)},
                start_new_session=True,
            )
        self.sid = self.proc.pid

    def wait_ready(self, timeout: float = 120.0) -> None:
        deadline = time.monotonic() + timeout
        while READY not in self.log_path.read_text(errors="replace"):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"Ray node {self.name} did not start:\n{self.log()}")
            time.sleep(0.3)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")[-4000:]

    def processes(self) -> list[int]:
        return session(self.sid)

    def raylet_pid(self) -> int:
        (pid,) = [p for p in self.processes() if "/raylet/raylet " in _cmdline(p)]
        return pid

    def busy_workers(self) -> list[int]:
        """Worker processes of this node executing a task (Ray names them ``ray::<task>``)."""
        return [
            p
            for p in self.processes()
            if _cmdline(p).startswith("ray::") and "IDLE" not in _cmdline(p)
            and "Agent" not in _cmdline(p)
        ]  # fmt: skip

    def listening(self) -> set[tuple[str, int]]:
        """Where the node's processes accept connections."""
        return listening(self.processes())

    def temp_files(self, pattern: str) -> list[Path]:
        """Files matching ``pattern`` in the temporary folders of this node's tasks."""
        return sorted(self.tmp.glob(f"*/{pattern}"))

    def pause(self) -> None:
        """SIGSTOP every process of the node, the raylet first (so that it starts no worker
        after the others are listed): until :meth:`resume` or :meth:`kill`, its tasks neither
        compute nor send anything, and what their files show stays what they have done."""
        stopped: set[int] = set()
        raylet = self.raylet_pid()
        while left := [p for p in [raylet, *self.processes()] if p not in stopped]:
            for pid in left:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGSTOP)
                stopped.add(pid)

    def resume(self) -> None:
        """SIGCONT every process of the node (after :meth:`pause`)."""
        for pid in self.processes():
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGCONT)

    def kill(self) -> None:
        """SIGKILL the node's raylet, then every other process of it: the node is lost as if
        its machine went away, its workers, object store and agents with it, and nothing it
        had not sent yet reaches a driver. (A worker outlives a raylet killed alone by up to
        a second, until its periodic check of the raylet, and meanwhile goes on computing
        and sending its task's outputs straight to their owner.)"""
        raylet = self.raylet_pid()
        os.kill(raylet, signal.SIGKILL)
        for pid in self.processes():
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)

    def alive(self) -> bool:
        return bool(self.processes())

    def stop(self, grace: float = 5.0) -> None:
        """End the node's session: SIGTERM, then SIGKILL after ``grace`` seconds."""
        for sig, wait in ((signal.SIGTERM, grace), (signal.SIGKILL, 10.0)):
            for pid in self.processes():
                try:
                    os.kill(pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            while self.processes() and time.monotonic() < deadline:
                time.sleep(0.2)
            if not self.processes():
                break
        self.proc.wait(timeout=10)
        left = self.processes()
        assert not left, f"Ray node {self.name}: processes {left} outlived SIGKILL"
        shutil.rmtree(self.temp_dir, ignore_errors=True)


class RayCluster:
    """A head node and worker nodes on 127.0.0.1, each in its own folder under ``folder``."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        token = secrets.token_hex(32)
        self.env = {
            **os.environ,
            "RAY_AUTH_TOKEN": token,
            "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
            "RAY_USAGE_STATS_ENABLED": "0",
            # the head's autoscaler and dashboard metrics ports, fixed by default
            "AUTOSCALER_METRIC_PORT": str(free_port()),
            "DASHBOARD_METRIC_PORT": str(free_port()),
        }
        """The environment for the nodes and for every driver of this cluster."""
        self.env.pop("RAY_ADDRESS", None)
        self.nodes: list[RayNode] = []

    def start_head(self, num_cpus: int) -> RayNode:
        args = [*RAY, "start", "--head", "--port", str(self.port)]
        args += ["--num-cpus", str(num_cpus), "--resources", json.dumps({"head_node": 1})]
        args += ["--include-dashboard", "false", "--dashboard-port", str(free_port())]
        args += ["--ray-client-server-port", str(free_port())]
        return self._start("head", args)

    def add_worker(self, num_cpus: int) -> RayNode:
        name = f"worker{len(self.nodes)}"
        args = [sys.executable, __file__, "start", "--address", self.address]
        args += ["--num-cpus", str(num_cpus), "--resources", json.dumps({"worker_node": 1})]
        return self._start(name, args)

    def _start(self, name: str, args: list[str]) -> RayNode:
        node = RayNode(name, args, self.folder / name, self.env)
        self.nodes.append(node)
        node.wait_ready()
        return node

    def stop(self) -> None:
        """Stop every node this cluster started, workers first."""
        errors = []
        for node in reversed(self.nodes):
            try:
                node.stop()
            except (AssertionError, subprocess.TimeoutExpired) as exc:
                errors.append(str(exc))
        assert not errors, errors


def _ray_start_on_loopback() -> None:
    """``ray start`` for a worker node on 127.0.0.1 (see the module docstring)."""
    from ray._private import ray_constants, services
    from ray.scripts.scripts import main

    ray_constants.ENABLE_RAY_CLUSTER = True  # allow joining a cluster ...
    services.resolve_ip_for_localhost = lambda host: host  # ... and keep 127.0.0.1
    sys.argv[0] = "ray"
    main()


if __name__ == "__main__":
    _ray_start_on_loopback()
