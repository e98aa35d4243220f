"""Runs as Ray tasks that send their checkpoints to the driver, and the driver's loop that
stores them and retries a lost run from its latest checkpoint.

Each run is one Ray task of one CPU: :func:`run_task`, a generator (Ray's streaming generator)
whose messages reach the driver while the run goes on:

* ``("started", {"cycle": c, "node": id})`` first: the cycle the run starts from (0, or its
  checkpoint's) and the Ray node it runs on;
* ``("checkpoint", data)`` after each run checkpoint (every ``checkpoint_every`` cycles,
  reproduce/resume.py): the checkpoint file's bytes;
* ``("result", files)`` last: the finished run's files (name -> bytes) as
  ``reproduce.store.save_result`` stored them in a temporary folder of the worker.

The driver (:func:`map_runs_on_ray`) writes each checkpoint to
``OUT/runs/<config_hash>_<seed>.ckpt.safetensors``, the file the local pool keeps, and a
finished run's files into ``OUT/runs`` (each atomically, the JSON last), then removes the
checkpoint. Only bytes travel, through Ray: the workers need no shared file system.

Retries are the driver's, not Ray's (the tasks have ``max_retries=0``, so that a retry can
carry newer arguments): when a task's worker, node or output is lost (:data:`LOST`), the
driver submits the run again with the bytes of the latest checkpoint it received, and the new
task continues from that cycle, bit-identically to a run that never stopped. An exception
raised by the run itself is not retried (it would fail again) and ends the sweep, every run
stored so far kept. A driver started again with ``--resume`` sends the checkpoints it finds in
``OUT/runs`` with the first submission the same way; without ``--resume`` they are not used.

The unit of retry is one task. A task that runs several runs (a batched reproduction) would
stream each run's checkpoints and results under its own name, so that only the lost batch's
unfinished runs are submitted again; that runner does not exist yet.
"""

from __future__ import annotations

import queue
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from growsnn_torch.checkpoint import atomic_write, from_bytes

from . import resume as resume_
from .config import ExperimentConfig
from .runner import Reporter, run_one
from .store import Job, save_result, start_network_path

#: What a run's task sends: ("started", {...}), ("checkpoint", bytes) or ("result", RunFiles).
Message = tuple[str, Any]
#: One stored run: file name -> bytes (as save_result wrote them).
RunFiles = dict[str, bytes]
#: The body of a run's Ray task: (config dict, seed, checkpoint bytes or None, cycles
#: between checkpoints[, the bytes of the network a run that continues another starts
#: from: passed for those runs only]) -> messages.
Task = Callable[..., Iterator[Message]]
#: Ray errors after which a run is submitted again (names in ``ray.exceptions``): its worker
#: process died, its node died, or an object it sent was lost with its node.
LOST = {"NodeDiedError": "node", "WorkerCrashedError": "worker", "ObjectLostError": "output"}


class _SendCheckpoints(Reporter):
    """Puts the bytes of every checkpoint the run writes on ``messages``."""

    def __init__(self, messages: queue.Queue[Message]) -> None:
        self.messages = messages

    def on_checkpoint(self, path: Path, cycle: int) -> None:
        self.messages.put(("checkpoint", path.read_bytes()))


def _node_id() -> str:
    try:
        import ray
    except ImportError:
        return ""
    return ray.get_runtime_context().get_node_id() if ray.is_initialized() else ""


def run_task(
    config: dict[str, Any],
    seed: int,
    checkpoint: bytes | None = None,
    checkpoint_every: int = 0,
    start_network: bytes | None = None,
) -> Iterator[Message]:
    """One run (config, seed) with one torch thread, continued from ``checkpoint`` (bytes of a
    run checkpoint) if given; yields the messages of the module docstring.
    ``start_network``: the bytes of the network checkpoint that a run continuing another
    (``config["continues"]``) starts from, sent by the driver, which has that run stored.

    The run goes on in a thread of this task, so that its checkpoints are sent while it runs;
    its exception, if any, is raised here."""
    import torch

    torch.set_num_threads(1)
    cfg = ExperimentConfig.from_dict(config)
    with tempfile.TemporaryDirectory(prefix="growsnn-run-") as tmp:
        ckpt = resume_.checkpoint_path(tmp, cfg, seed)
        start = 0
        if checkpoint is not None:
            atomic_write(ckpt, lambda fh: fh.write(checkpoint))
            start = resume_.verify(ckpt, cfg, seed)["cycle"]
        yield "started", {"cycle": start, "node": _node_id()}
        messages: queue.Queue[Message] = queue.Queue()

        def work() -> None:
            try:
                network = None if start_network is None else from_bytes(start_network, "start")
                result = run_one(
                    cfg,
                    seed,
                    [_SendCheckpoints(messages)],
                    checkpoint=ckpt,
                    checkpoint_every=checkpoint_every,
                    resume=checkpoint is not None,
                    start_network=network,
                )
                folder = Path(tmp) / "run"
                save_result(result, folder)
                messages.put(("result", {p.name: p.read_bytes() for p in sorted(folder.iterdir())}))
            except BaseException as exc:  # noqa: BLE001 - handed to the task's own thread
                messages.put(("error", exc))

        thread = threading.Thread(target=work, name=f"run-{seed}", daemon=True)
        thread.start()
        while True:
            kind, payload = messages.get()
            if kind == "error":
                raise payload
            yield kind, payload
            if kind == "result":
                break
        thread.join()


def store_files(files: RunFiles, runs_dir: Path) -> Path:
    """Write one run's files (from :func:`run_task`) into ``runs_dir``, each atomically, the
    JSON last (its presence marks the run finished). Returns the JSON's path."""
    (result,) = [n for n in files if n.endswith(".json")]
    for name in [n for n in files if n != result] + [result]:
        if Path(name).name != name:
            raise ValueError(f"a Ray task returned a file name with a folder: {name!r}")
        data = files[name]
        atomic_write(runs_dir / name, lambda fh, data=data: fh.write(data))
    return runs_dir / result


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def map_runs_on_ray(
    ray: Any,
    task: Task,
    jobs: Sequence[Job],
    runs_dir: Path,
    on_done: Callable[[], None] = lambda: None,
    max_retries: int = 3,
    checkpoint_every: int = 0,
    resume: bool = False,
) -> None:
    """Run every job as a Ray task of ``task`` (see the module docstring) on the connected
    ``ray``; store each finished run under ``runs_dir`` and call ``on_done()``. A run whose
    task is lost is submitted again up to ``max_retries`` times, from its latest checkpoint.
    The first failure is raised; the tasks still running are then cancelled (their latest
    checkpoints stay in ``runs_dir`` for ``--resume``). About two tasks per CPU of the
    cluster are submitted at a time, the others as runs end."""
    remote = ray.remote(num_cpus=1, max_retries=0, num_returns="streaming")(task)
    lost = {getattr(ray.exceptions, name): what for name, what in LOST.items()}
    ckpts = [resume_.checkpoint_path(runs_dir, c, s) for c, s in jobs]
    held = {i for i, path in enumerate(ckpts) if resume and path.is_file()}
    """Jobs whose checkpoint file is theirs to continue from: received from a task now, or
    kept from an earlier invocation and resumed."""
    attempts = [0] * len(jobs)
    pending: dict[Any, int] = {}  # a task's message stream -> its job

    def label(i: int) -> str:
        config, seed = jobs[i]
        return f"run {config.controller} seed {seed} (config {config.config_hash()[:12]})"

    def submit(i: int) -> None:
        config, seed = jobs[i]
        data = ckpts[i].read_bytes() if i in held else None
        network = start_network_path(runs_dir, config, seed)
        extra = () if network is None else (network.read_bytes(),)
        attempts[i] += 1
        pending[remote.remote(config.to_dict(), seed, data, checkpoint_every, *extra)] = i

    waiting = list(range(len(jobs)))  # jobs to submit, retries first

    def fill() -> None:
        """Keep about two tasks per CPU of the cluster submitted: a resumed run's checkpoint
        travels with its task, so submitting a whole resumed sweep at once would hold every
        checkpoint in Ray's object store together."""
        window = max(2, int(2 * ray.cluster_resources().get("CPU", 1)))
        while waiting and len(pending) < window:
            submit(waiting.pop(0))

    fill()
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for stream in ready:
                i = pending[stream]
                try:
                    kind, payload = ray.get(next(stream))
                except StopIteration:
                    raise RuntimeError(f"{label(i)}: its task ended without a result") from None
                except tuple(lost) as exc:
                    del pending[stream]
                    if attempts[i] > max_retries:
                        raise
                    what = next(w for cls, w in lost.items() if isinstance(exc, cls))
                    _say(
                        f"{label(i)}: {what} lost ({type(exc).__name__}); "
                        f"retry {attempts[i]} of {max_retries}"
                    )
                    waiting.insert(0, i)
                    fill()
                    continue
                if kind == "started" and payload["cycle"] > 0:
                    node = payload["node"][:12]
                    _say(f"{label(i)}: continues from cycle {payload['cycle']} on node {node}")
                elif kind == "checkpoint":
                    atomic_write(ckpts[i], lambda fh, data=payload: fh.write(data))
                    held.add(i)
                elif kind == "result":
                    del pending[stream]
                    store_files(payload, runs_dir)
                    ckpts[i].unlink(missing_ok=True)  # the result supersedes the checkpoint
                    on_done()
                    fill()
    except BaseException:
        for stream in pending:  # runs not finished; finished ones stay stored
            ray.cancel(stream, force=True)
        raise


__all__ = ["LOST", "Message", "RunFiles", "Task", "map_runs_on_ray", "run_task", "store_files"]
