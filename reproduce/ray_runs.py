"""Runs as Ray tasks that send their checkpoints to the driver, and the driver's loop that
stores them and retries a lost task's unfinished runs from their latest checkpoints.

Each task runs the seeds of one config (one run, or a batch of runs stepped together,
reproduce/batch.py) on one CPU: :func:`run_task`, a generator (Ray's streaming generator)
whose messages reach the driver while the runs go on:

* ``("started", {"cycles": {seed: c}, "node": id})`` first: the cycle each run starts from
  (0, or its checkpoint's) and the Ray node they run on;
* ``("checkpoint", {"seed": s, "data": data, "at": n})`` after each run checkpoint (every
  ``checkpoint_every`` cycles, reproduce/resume.py): the bytes the checkpoint wrote into the
  run's checkpoint log (one frame: the run's state and the records since the frame before),
  and the byte of the log they start at (0: the log's first frame);
* ``("result", {"seed": s, "files": files})`` as each run ends (a batch's runs when their
  batch ends): the finished run's files (name -> bytes) as ``reproduce.store.save_result``
  stored them in a temporary folder of the worker.

The driver (:func:`map_runs_on_ray`) writes each checkpoint's bytes at their byte of
``OUT/runs/<config_hash>_<seed>.ckpt.safetensors`` (:func:`reproduce.resume.write_at`), so
that it holds the log the local pool keeps, and a finished run's files into ``OUT/runs``
(each atomically, the JSON last), then removes the checkpoint. Only bytes travel, through
Ray: the workers need no shared file system.

Retries are the driver's, not Ray's (the tasks have ``max_retries=0``, so that a retry can
carry newer arguments): when a task's worker, node or output is lost (:data:`LOST`), the
driver submits its unfinished runs again, as one task, with the bytes of the checkpoint log
it holds for each, and each run continues from its latest frame, bit-identically to
a run that never stopped (runs at different cycles step as batches of one cycle each, one
after another). An exception raised by a run itself is not retried (it would fail again)
and ends the sweep, every run stored so far kept. A driver started again with ``--resume``
sends the checkpoints it finds in ``OUT/runs`` with the first submission the same way
(grouping the runs that continue from one cycle into batches); without ``--resume`` they
are not used.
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
from .batch import Task as RunsTask
from .batch import run_seeds, start_cycles, tasks_of
from .config import ExperimentConfig
from .runner import Reporter, RunResult
from .store import Job, save_result, start_network_path

#: What a task sends: ("started", {...}), ("checkpoint", {...}) or ("result", {...}).
Message = tuple[str, Any]
#: One stored run: file name -> bytes (as save_result wrote them).
RunFiles = dict[str, bytes]
#: The body of a Ray task: (config dict, seeds, checkpoint bytes by seed, cycles between
#: checkpoints[, start network bytes by seed: passed for a config that continues other runs
#: only]) -> messages.
Task = Callable[..., Iterator[Message]]
#: Ray errors after which a task's runs are submitted again (names in ``ray.exceptions``):
#: its worker process died, its node died, or an object it sent was lost with its node.
LOST = {"NodeDiedError": "node", "WorkerCrashedError": "worker", "ObjectLostError": "output"}


class _Send(Reporter):
    """Puts the bytes every checkpoint of the runs appends to its log (``sent[path]``: the
    bytes of the log at ``path`` the driver holds already), and each finished run's files
    (stored under ``folder``), on ``messages``."""

    def __init__(
        self,
        messages: queue.Queue[Message],
        seeds: dict[Path, int],
        folder: Path,
        sent: dict[Path, int],
    ) -> None:
        self.messages, self.seeds, self.folder, self.sent = messages, seeds, folder, sent

    def on_checkpoint(self, path: Path, cycle: int) -> None:
        at = self.sent[path]
        with path.open("rb") as fh:
            fh.seek(at)
            data = fh.read()
        self.sent[path] = at + len(data)
        self.messages.put(("checkpoint", {"seed": self.seeds[path], "data": data, "at": at}))

    def on_run_end(self, result: RunResult) -> None:
        folder = self.folder / str(result.seed)
        save_result(result, folder)
        files = {p.name: p.read_bytes() for p in sorted(folder.iterdir())}
        self.messages.put(("result", {"seed": result.seed, "files": files}))


def _node_id() -> str:
    try:
        import ray
    except ImportError:
        return ""
    return ray.get_runtime_context().get_node_id() if ray.is_initialized() else ""


def run_task(
    config: dict[str, Any],
    seeds: Sequence[int],
    checkpoints: dict[int, bytes] | None = None,
    checkpoint_every: int = 0,
    start_networks: dict[int, bytes] | None = None,
) -> Iterator[Message]:
    """The runs (config, seed) of ``seeds`` with one torch thread (one seed: alone; more: a
    batch, :func:`reproduce.batch.run_seeds`), each continued from ``checkpoints[seed]``
    (the bytes of its checkpoint log; a torn last frame is ignored) if given; yields the
    messages of the module docstring.
    ``start_networks[seed]``: the bytes of the network file that a run continuing another
    (``config["continues"]``) starts from, sent by the driver, which has that run stored;
    not sent for a run with a checkpoint (which holds its network whole).

    The runs go on in a thread of this task, so that their checkpoints are sent while they
    run; their exception, if any, is raised here."""
    import torch

    torch.set_num_threads(1)
    cfg = ExperimentConfig.from_dict(config)
    seeds = [int(s) for s in seeds]
    checkpoints = checkpoints or {}
    with tempfile.TemporaryDirectory(prefix="growsnn-run-") as tmp:
        paths = {resume_.checkpoint_path(tmp, cfg, s): s for s in seeds}
        for path, seed in paths.items():
            if seed in checkpoints:
                data = checkpoints[seed]
                atomic_write(path, lambda fh, data=data: fh.write(data))
        cycles = {s: resume_.start_cycle(p, cfg, s) for p, s in paths.items()}
        sent = {p: resume_.log_end(p).size for p in paths}  # (what the driver holds)
        yield "started", {"cycles": cycles, "node": _node_id()}
        messages: queue.Queue[Message] = queue.Queue()

        def work() -> None:
            try:
                send = _Send(messages, paths, Path(tmp) / "run", sent)
                starts = None
                if start_networks is not None:
                    starts = [
                        from_bytes(start_networks[s], f"start network of seed {s}")
                        if s in start_networks
                        else None
                        for s in seeds
                    ]
                run_seeds(cfg, seeds, [send], start_networks=starts, checkpoints=tmp,
                          checkpoint_every=checkpoint_every, resume=True)  # fmt: skip
                messages.put(("done", None))
            except BaseException as exc:  # noqa: BLE001 - handed to the task's own thread
                messages.put(("error", exc))

        thread = threading.Thread(target=work, name=f"runs-{seeds[0]}", daemon=True)
        thread.start()
        while True:
            kind, payload = messages.get()
            if kind == "error":
                raise payload
            if kind == "done":
                break
            yield kind, payload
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


def _start_bytes(runs_dir: Path, config: ExperimentConfig, seed: int) -> bytes:
    """The bytes of the stored network that run (config, seed) starts from."""
    path = start_network_path(runs_dir, config, seed)
    assert path is not None  # (config.continues is set)
    return path.read_bytes()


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
    batch: bool = False,
) -> None:
    """Run every job in Ray tasks of ``task`` (see the module docstring) on the connected
    ``ray``: one run each, or with ``batch`` the runs of each config in batches sized for
    the CPUs of the cluster (:func:`reproduce.batch.tasks_of`). Store each finished run
    under ``runs_dir`` and call ``on_done()``. The unfinished runs of a lost task are
    submitted again up to ``max_retries`` times, each from its latest checkpoint. The first
    failure is raised; the tasks still running are then cancelled (their runs' latest
    checkpoints stay in ``runs_dir`` for ``--resume``). About two tasks per CPU of the
    cluster are submitted at a time, the others as tasks end."""
    remote = ray.remote(num_cpus=1, max_retries=0, num_returns="streaming")(task)
    lost = {getattr(ray.exceptions, name): what for name, what in LOST.items()}
    index = {(c.config_hash(), s): i for i, (c, s) in enumerate(jobs)}
    ckpts = [resume_.checkpoint_path(runs_dir, c, s) for c, s in jobs]
    held = {i for i, path in enumerate(ckpts) if resume and path.is_file()}
    """Jobs whose checkpoint file is theirs to continue from: received from a task now, or
    kept from an earlier invocation and resumed."""
    cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
    start = start_cycles(jobs, runs_dir) if batch and resume else None
    waiting: list[tuple[RunsTask, int]] = [(t, 1) for t in tasks_of(jobs, cpus, batch, start)]
    """Tasks to submit (retries first), each with its attempt number."""
    pending: dict[Any, tuple[RunsTask, int]] = {}  # a task's message stream -> its runs, attempt

    def label(config: ExperimentConfig, seeds: list[int]) -> str:
        which = f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {','.join(map(str, seeds))}"
        runs = "run" if len(seeds) == 1 else "runs"
        return f"{runs} {config.controller} {which} (config {config.config_hash()[:12]})"

    def job(config: ExperimentConfig, seed: int) -> int:
        return index[(config.config_hash(), int(seed))]

    def submit(runs: RunsTask, attempt: int) -> None:
        config, seeds = runs
        data = {s: ckpts[job(config, s)].read_bytes() for s in seeds if job(config, s) in held}
        starts = ()  # (only for a config that continues other runs: the task's fifth argument)
        if config.continues is not None:
            starts = ({s: _start_bytes(runs_dir, config, s) for s in seeds if s not in data},)
        stream = remote.remote(config.to_dict(), list(seeds), data, checkpoint_every, *starts)
        pending[stream] = ((config, list(seeds)), attempt)

    def fill() -> None:
        """Keep about two tasks per CPU of the cluster submitted: a resumed run's checkpoint
        travels with its task, so submitting a whole resumed sweep at once would hold every
        checkpoint in Ray's object store together."""
        window = max(2, int(2 * ray.cluster_resources().get("CPU", 1)))
        while waiting and len(pending) < window:
            submit(*waiting.pop(0))

    fill()
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for stream in ready:
                (config, seeds), attempt = pending[stream]
                try:
                    kind, payload = ray.get(next(stream))
                except StopIteration:
                    raise RuntimeError(
                        f"{label(config, seeds)}: its task ended without a result"
                    ) from None
                except tuple(lost) as exc:
                    del pending[stream]
                    if attempt > max_retries:
                        raise
                    what = next(w for cls, w in lost.items() if isinstance(exc, cls))
                    _say(
                        f"{label(config, seeds)}: {what} lost ({type(exc).__name__}); "
                        f"retry {attempt} of {max_retries}"
                    )
                    waiting.insert(0, ((config, seeds), attempt + 1))
                    fill()
                    continue
                if kind == "started":
                    node = payload["node"][:12]
                    for seed, cycle in payload["cycles"].items():
                        if cycle > 0:
                            run = label(config, [seed])
                            _say(f"{run}: continues from cycle {cycle} on node {node}")
                elif kind == "checkpoint":
                    i = job(config, payload["seed"])
                    resume_.write_at(ckpts[i], payload["data"], payload["at"])
                    held.add(i)
                elif kind == "result":
                    i = job(config, payload["seed"])
                    store_files(payload["files"], runs_dir)
                    ckpts[i].unlink(missing_ok=True)  # the result supersedes the checkpoint
                    held.discard(i)
                    seeds.remove(int(payload["seed"]))  # (a retry sends only the others)
                    on_done()
                    if not seeds:
                        del pending[stream]
                        fill()
    except BaseException:
        for stream in pending:  # tasks not finished; finished runs stay stored
            ray.cancel(stream, force=True)
        raise


__all__ = ["LOST", "Message", "RunFiles", "Task", "map_runs_on_ray", "run_task", "store_files"]
