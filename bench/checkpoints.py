"""What run checkpoints cost: appended frames against rewriting the records so far.

    python bench/checkpoints.py [--quick]

Two paths, both through ``reproduce.resume.save`` (the code the runs use):

- ``append``: today's checkpoint, one frame appended to the run's log (its state and the
  records of the cycles since the frame before);
- ``rewrite``: each checkpoint a log begun again (``LoopState.log`` reset), i.e. one frame
  with the run's state and ALL its records so far, replacing the file atomically (fsync and
  rename): what every checkpoint cost with format version 1.

Measured side by side in one run:

- :func:`frame_costs`: one run's checkpoints at every checkpoint cycle of a full run
  (2000, 4000, ... of 20000 by default), the two paths alternated, ``repeats`` times: mean
  wall and CPU ms per checkpoint, and the bytes one run writes. The run's state is a real
  run's (a kinematic growsnn run of a few hundred cycles); its records are the size of the
  full run's at each of those cycles (their values do not change what a write costs);
- :func:`batch_costs`: a whole batch of ``n`` runs (``reproduce.batch.run_batch``, each in a
  fresh process, one after another) without checkpoints (``none``: ``checkpoint_every`` 0),
  and with checkpoints every ``every`` cycles by each path: wall and CPU seconds, the time
  spent in the checkpoints' writes, and the bytes written.

Nothing here asserts a speed; ``bench/run.py`` takes its figures from these functions.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # reproduce/ when not installed

from reproduce import resume  # noqa: E402
from reproduce.batch import Robot, run_batch, start_batch, step_batch  # noqa: E402
from reproduce.config import ExperimentConfig  # noqa: E402
from reproduce.runner import CheckpointWriter, RunRecords  # noqa: E402

PATHS = ("append", "rewrite")


class CountedSaves:
    """:func:`reproduce.resume.save` by one path (``rewrite``: each time a log begun again,
    with all the records so far, as a checkpoint wrote before logs), adding up the wall and
    CPU seconds and the bytes of every write."""

    def __init__(self, rewrite: bool) -> None:
        self.save, self.rewrite = resume.save, rewrite
        self.seconds, self.cpu_seconds, self.bytes, self.count = 0.0, 0.0, 0, 0

    def __call__(self, path: Any, config: ExperimentConfig, seed: int, state: Any) -> Any:
        if self.rewrite:
            state = dataclasses.replace(state, log=resume.LogEnd())
        c0, t0 = time.process_time(), time.perf_counter()
        end = self.save(path, config, seed, state)
        self.seconds += time.perf_counter() - t0
        self.cpu_seconds += time.process_time() - c0
        self.bytes += end.size - state.log.size
        self.count += 1
        return end


def frame_costs(cycles: int = 20000, every: int = 2000, repeats: int = 3) -> dict[str, Any]:
    """One run's checkpoints at cycles every, 2 every, ... < ``cycles``, by each path
    (alternated, ``repeats`` times): ``{path: {"ms", "cpu_ms", "bytes", "checkpoints"}}``:
    the mean wall and CPU ms of a checkpoint's write, the bytes a run's checkpoints write
    (one repeat) and how many it writes."""
    small = ExperimentConfig(cycles=300)
    batch = start_batch(small, [0])
    step_batch(batch)
    config = ExperimentConfig(cycles=cycles)
    records = RunRecords.empty(cycles, config.record_every)
    records.start_pose[:] = batch.records.start_pose[0]
    robot, controller = Robot(batch.env, 0), batch.controllers[0]
    counted = {p: CountedSaves(rewrite=p == "rewrite") for p in PATHS}
    save = resume.save
    try:
        with tempfile.TemporaryDirectory(prefix="bench-ckpt-") as tmp:
            for repeat in range(repeats):
                writers = {
                    p: CheckpointWriter(
                        Path(tmp) / f"{p}{resume.SUFFIX}", config, 0, every, records, 0.0
                    )
                    for p in PATHS
                }
                for k, done in enumerate(range(every, cycles, every)):
                    for path in PATHS if (k + repeat) % 2 == 0 else PATHS[::-1]:
                        resume.save = counted[path]
                        writers[path].save(robot, controller, done, batch.obs[0], 0.0)
    finally:
        resume.save = save
        batch.env.close()
    n = len(range(every, cycles, every))
    return {
        p: {
            "ms": 1e3 * c.seconds / c.count,
            "cpu_ms": 1e3 * c.cpu_seconds / c.count,
            "bytes": c.bytes // repeats,
            "checkpoints": n,
        }
        for p, c in counted.items()
    }


def batch_run(how: str, n: int, cycles: int, every: int) -> dict[str, Any]:
    """In this process: a batch of ``n`` default growsnn runs of ``cycles`` cycles
    checkpointed every ``every`` cycles by path ``how`` (``none``: not at all); its wall and
    CPU seconds, the seconds and bytes of its checkpoints' writes."""
    config = ExperimentConfig(cycles=cycles)
    save = resume.save
    counted = CountedSaves(rewrite=how == "rewrite")
    resume.save = counted
    try:
        with tempfile.TemporaryDirectory(prefix="bench-ckpt-") as tmp:
            c0, t0 = time.process_time(), time.perf_counter()
            run_batch(config, range(n), checkpoints=tmp,
                      checkpoint_every=0 if how == "none" else every)  # fmt: skip
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        resume.save = save
    return {
        "how": how,
        "wall_s": wall,
        "cpu_s": cpu,
        "checkpoint_s": counted.seconds,
        "checkpoint_cpu_s": counted.cpu_seconds,
        "checkpoint_bytes": counted.bytes,
        "checkpoints": counted.count,
    }


def batch_costs(n: int, cycles: int, every: int) -> dict[str, dict[str, Any]]:
    """:func:`batch_run` for ``none`` and each path, each in a fresh process (its memory and
    collector its own), one after another: ``{how: figures}``."""
    out = {}
    for how in ("none", *PATHS):
        args = [sys.executable, __file__, "--batch-of", how, str(n), str(cycles), str(every)]
        proc = subprocess.run(
            args, capture_output=True, text=True, check=True,
            env=dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1"),
        )  # fmt: skip
        out[how] = json.loads(proc.stdout.strip().splitlines()[-1])
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a smoke run (seconds)")
    parser.add_argument("--batch-of", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.batch_of:  # (the child of batch_costs)
        how, n, cycles, every = args.batch_of
        print(json.dumps(batch_run(how, int(n), int(cycles), int(every))))
        return
    cycles, every, n = (2000, 200, 5) if args.quick else (20000, 2000, 25)
    frames = frame_costs(cycles, every, 1 if args.quick else 3)
    for path, f in frames.items():
        print(f"{path:>8}: {f['ms']:.1f} ms ({f['cpu_ms']:.1f} ms CPU) per checkpoint, "
              f"{f['bytes'] / 1e6:.1f} MB per run of {cycles} cycles")  # fmt: skip
    batches = batch_costs(n, cycles, every)
    none = batches["none"]["wall_s"]
    for how, b in batches.items():
        print(f"{how:>8}: {n} runs x {cycles} cycles in {b['wall_s']:.1f} s "
              f"({b['wall_s'] / none:.3f}x none; CPU {b['cpu_s']:.1f} s), checkpoints "
              f"{b['checkpoint_s']:.2f} s, {b['checkpoint_bytes'] / 1e6:.0f} MB")  # fmt: skip
    print(f"load average (1/5/15 min) {'/'.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
