"""Watch a run: a video (MP4 or GIF) of the robot in its world and of the network driving it.

    python reproduce/video.py --seed 0 --cycles 3000 --out out-video       # a new run, live
    python reproduce/video.py --from-run out/runs/<hash>_<seed>.json --cycles 2000
    python reproduce/video.py --from-checkpoint network.safetensors --format gif

Each frame (every ``--every`` cycles, and one at the last cycle) shows three panels:

* the world from above (``sim.plot.plot_trajectory``): walls, the path so far, crashes as red
  crosses, the robot's footprint and its six sonar cones (30°, as long as each reading; red
  below the near range of the coding), numbered in observation order;
* the network (``growsnn_torch.plot_network``), a yellow halo behind each neuron that fired
  since the last frame (``growsnn_torch.RateMonitor``, larger for a higher rate), its sonar
  inputs and motor outputs labelled: input ``2k`` is sonar ``k``'s "far" neuron (its
  current grows with the reading), ``2k+1`` its "near" neuron; each wheel has a forward and a
  backward output neuron;
* a spike raster of the last ``--raster-seconds`` (``growsnn_torch.SpikeMonitor`` and
  ``plot_raster``), neurons by layer, inputs at the bottom.

Without ``--from-*`` the run is a new one, seeded as every script seeds a run
(``reproduce.runner.seed_everything``, ``env.reset(seed)``, the network's own generator), so
its path is the path that ``table1.py`` records for the same configuration and seed. With
``--from-run`` (a stored result: ``OUT/runs/<hash>_<seed>.json``) or ``--from-checkpoint``
(a network checkpoint such as ``OUT/runs/<hash>_<seed>.safetensors`` or MLflow's
``network.safetensors``, or a run checkpoint ``*.ckpt.safetensors``) the stored network drives
on, learning and growing, for ``--cycles`` more cycles in a world started afresh; its network
parameters are the stored ones (``--set network.*`` is refused), the rest is the stored run's
configuration (``--from-run``) or the flags'.

Writes OUT/run.mp4 (or OUT/run.gif), OUT/last_frame.png, OUT/video.json (configuration, seed,
source, frames, crashes, final network size), OUT/network.safetensors (the final network)
and, for a stored network, OUT/start_network.safetensors (the network it started from, so that
the MLflow run alone can repeat the video).
Tracked in MLflow (experiment "video": params = configuration and flags, the video and those
files as artifacts) unless ``--no-mlflow``. A bad flag or file stops the script with one line
and exit code 2 before anything is written.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

import growsnn_torch
from growsnn_torch import (
    Network,
    RateMonitor,
    SpikeMonitor,
    io_labels,
    plot_network,
    plot_raster,
)
from growsnn_torch.checkpoint import CheckpointError, from_bytes
from reproduce import cli
from reproduce.baselines import frozen
from reproduce.config import ConfigError, ExperimentConfig, check_world
from reproduce.resume import SUFFIX as RUN_CHECKPOINT_SUFFIX
from reproduce.resume import RunCheckpointError, read
from reproduce.runner import make_controller, seed_everything
from reproduce.store import load_result, write_json
from sim import PeoplebotWanderEnv, WanderConfig, resolve_world
from sim.plot import plot_trajectory
from sim.robot import ALL_SONARS, LENGTH_M, SONAR_BEAM_DEG, WIDTH_M

if TYPE_CHECKING:
    from matplotlib.axes import Axes

FORMATS = ("mp4", "gif")
#: Frame size in inches (16:9); ``--dpi`` sets the pixels: 80 → 1280x720.
FRAME_INCHES = (16.0, 9.0)
DEFAULT_DPI = {"mp4": 80, "gif": 60}
WHEELS = ("left", "right")
"""Motor ``m`` of the decoder drives wheel ``WHEELS[m]`` (the env's action is (left, right))."""


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{value} is not a finite number > 0")
    return value


positive_float.__name__ = "number > 0"


@dataclass(frozen=True)
class Args:
    """Flags of this script."""

    cycles: int = cli.flag(
        3000, "control cycles to drive (after the stored ones)", cli.positive_int
    )
    seed: int | None = cli.flag(
        None,
        "seed of the world and of a new network (default: 0; with --from-run the run's seed)",
        cli.non_negative_int,
    )
    out: Path = cli.flag(Path("out-video"), "output folder", type=Path)
    format: str = cli.flag("mp4", "video format", choices=FORMATS)
    every: int = cli.flag(10, "cycles between two frames (a cycle is 0.1 s)", cli.positive_int)
    fps: int = cli.flag(10, "frames per second of the video", cli.positive_int)
    raster_seconds: float = cli.flag(10.0, "seconds of spikes in the raster", positive_float)
    dpi: int | None = cli.flag(
        None, "pixels per inch of the 16x9 inch frame (default: 80 for mp4, 60 for gif)",
        cli.positive_int,
    )  # fmt: skip
    view_m: float | None = cli.flag(
        None,
        "width (m) of a world view that follows the robot (default: the whole world)",
        positive_float,
    )
    from_run: Path | None = cli.flag(
        None, "a stored run result (OUT/runs/<hash>_<seed>.json) whose network drives on",
        type=Path, metavar="RESULT_JSON",
    )  # fmt: skip
    from_checkpoint: Path | None = cli.flag(
        None, "a network checkpoint (.safetensors) or run checkpoint (.ckpt.safetensors)",
        type=Path, metavar="PATH",
    )  # fmt: skip
    map: str | None = cli.flag(
        None, "a MobileRobots .map world instead of the office", metavar="PATH"
    )
    set: tuple[str, ...] = cli.flag((), "config overrides, e.g. coding.motor_gain=1")
    no_mlflow: bool = cli.flag(False, "do not track in MLflow")
    no_progress: bool = cli.flag(False, "no progress bar")
    dry_run: bool = cli.flag(
        False,
        "print the resolved configuration (JSON) and the plan, then exit without running or "
        "writing anything",
    )


@dataclass
class Start:
    """What the run starts from: its configuration, seed, and a stored network (or None)."""

    config: ExperimentConfig
    seed: int
    network: Network | None
    source: str
    """``live``, or the stored file the network came from."""


# ---------------------------------------------------------------------- validation
def stored_network(parser: cli.Parser, args: Args) -> tuple[ExperimentConfig | None, int, Network]:
    """The stored network of ``--from-run`` / ``--from-checkpoint``, with the stored run's
    configuration and seed (``--from-run``; None and 0 for a checkpoint)."""
    if args.from_run is not None:
        path = args.from_run
        if not path.is_file():
            parser.fail(
                f"--from-run {str(path)!r}: no such file; expected OUT/runs/<hash>_<seed>.json"
            )
        try:
            result = load_result(path)
        except (OSError, ValueError, KeyError, TypeError, ConfigError, CheckpointError) as exc:
            parser.fail(f"--from-run {str(path)!r}: not a readable stored run ({exc})")
        if result.network is None:
            parser.fail(
                f"--from-run {str(path)!r}: a run of controller {result.config.controller!r} "
                "has no network to show"
            )
        return result.config, result.seed, result.network
    path = args.from_checkpoint
    assert path is not None
    if not path.is_file():
        parser.fail(f"--from-checkpoint {str(path)!r}: no such file")
    try:
        if path.name.endswith(RUN_CHECKPOINT_SUFFIX):
            _, tensors = read(path.read_bytes(), str(path))
            if "controller.network" not in tensors:
                parser.fail(f"--from-checkpoint {str(path)!r}: a run checkpoint without a network")
            network = from_bytes(tensors["controller.network"].numpy().tobytes(), str(path))
        else:
            network = growsnn_torch.load(path)
    except (OSError, CheckpointError, RunCheckpointError) as exc:
        parser.fail(f"--from-checkpoint {str(path)!r}: {exc}")
    return None, 0, network


def resolve_start(parser: cli.Parser, args: Args) -> Start:
    """Check every flag and file, and resolve what the run starts from (exit 2 on a mistake)."""
    cli.check_out(parser, args.out)
    if args.from_run is not None and args.from_checkpoint is not None:
        parser.fail("--from-run and --from-checkpoint: expected at most one of them")
    network = None
    seed, source = 0, "live"
    base = ExperimentConfig()
    if args.from_run is not None or args.from_checkpoint is not None:
        network_keys = [s for s in args.set if s.split("=")[0].strip().startswith("network.")]
        if network_keys:
            parser.fail(f"--set {network_keys[0]}: a stored network keeps its own parameters")
        stored, seed, network = stored_network(parser, args)
        base = stored or base
        source = str(args.from_run or args.from_checkpoint)
    seed = args.seed if args.seed is not None else seed
    try:
        changes: dict[str, Any] = {"cycles": args.cycles}
        if args.map is not None:
            changes["world"] = str(Path(args.map).expanduser().resolve())
        if network is not None:
            # the stored network is the start (of a run that continued another, too)
            changes["continues"] = None
            if network.config != frozen(base.network):
                changes["network"] = network.config
            # else a frozen network (a hand-wired run, or one continued with learning off),
            # which drives on frozen: its θ_R = ∞ has no JSON form, so the configuration
            # keeps the section it was frozen from (the saved start network holds it whole)
        config = base.replace(**changes).with_overrides(args.set)
        check_world(config.env.world)  # (a stored run's .map too: it may be gone)
    except ConfigError as exc:
        parser.fail(str(exc))
    if config.controller not in ("growsnn", "handwired", "handwired_learning"):
        parser.fail(
            f"controller={config.controller!r}: a baseline without a network has nothing to "
            "show; expected growsnn, handwired or handwired_learning"
        )
    if args.format == "mp4":
        try:
            import imageio_ffmpeg

            imageio_ffmpeg.get_ffmpeg_exe()
        except (ImportError, RuntimeError) as exc:
            parser.fail(f"--format mp4: no ffmpeg ({exc}); try --format gif")
    return Start(config, seed, network, source)


# ---------------------------------------------------------------------- the frame
def sonar_names(config: ExperimentConfig) -> list[str]:
    """One name per input neuron: sonar ``k``'s heading, "far" (``2k``) and "near" (``2k+1``)."""
    names = []
    for k, index in enumerate(config.env.sonars):
        heading = ALL_SONARS[index][2]
        names += [f"sonar {k} ({heading:+.0f}°) far", f"sonar {k} ({heading:+.0f}°) near"]
    return names


def motor_names(config: ExperimentConfig) -> list[str]:
    """One name per output neuron: the wheel it drives and the direction (decoder pairs)."""
    names = [f"output {k}" for k in range(config.network.n_outputs)]
    for m, pair in enumerate(config.network.output_pairs):
        wheel = WHEELS[m] if m < len(WHEELS) else f"motor {m}"
        for k, direction in zip(pair, ("forward", "backward"), strict=True):
            names[k] = f"{wheel} wheel {direction}"
    return names


class FramePainter:
    """Draws one frame of the three panels on a bare Agg figure and returns its pixels."""

    def __init__(
        self,
        config: ExperimentConfig,
        network: Network,
        dpi: int,
        view_m: float | None,
        raster_cycles: int,
    ) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.config = config
        self.world = resolve_world(config.env.world)
        self.view_m = view_m
        self.raster_cycles = raster_cycles
        self.labels = io_labels(network, sonar_names(config), motor_names(config))
        self.mounts = [ALL_SONARS[i] for i in config.env.sonars]
        self.near_m = config.coding.sensor_near_range
        self.fig = Figure(figsize=FRAME_INCHES, dpi=dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        grid = self.fig.add_gridspec(
            2, 2, width_ratios=(1.0, 1.25), height_ratios=(1.5, 1.0),
            left=0.05, right=0.985, bottom=0.06, top=0.92, wspace=0.16, hspace=0.3,
        )  # fmt: skip
        self.world_ax = self.fig.add_subplot(grid[:, 0])
        self.network_ax = self.fig.add_subplot(grid[0, 1])
        self.raster_ax = self.fig.add_subplot(grid[1, 1])

    def draw(
        self,
        network: Network,
        monitor: SpikeMonitor,
        rates: RateMonitor,
        poses: np.ndarray,
        crashes: np.ndarray,
        sonar_m: np.ndarray,
        title: str,
    ) -> np.ndarray:
        """The frame as an (H, W, 3) uint8 array. ``poses``: (n, 3) x, y, yaw so far;
        ``rates``: the firing rates since the last frame, as halos in the network panel."""
        for ax in (self.world_ax, self.network_ax, self.raster_ax):
            ax.clear()
        plot_trajectory(self.world, poses, crashes, ax=self.world_ax)
        self._robot(self.world_ax, poses[-1], sonar_m)
        if self.view_m is not None:
            x, y, half = poses[-1][0], poses[-1][1], self.view_m / 2
            self.world_ax.set_xlim(x - half, x + half)
            self.world_ax.set_ylim(y - half, y + half)
        plot_network(network, ax=self.network_ax, labels=self.labels, activity=rates.rates())
        plot_raster(
            monitor,
            network,
            labels=self.labels,
            last_cycles=self.raster_cycles,
            seconds_per_cycle=WanderConfig.cycle_s,
            ax=self.raster_ax,
        )
        self.fig.suptitle(title, fontsize="medium")
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3].copy()

    def _robot(self, ax: Axes, pose: np.ndarray, sonar_m: np.ndarray) -> None:
        """The footprint and one cone per sonar, as long as its reading."""
        from matplotlib.patches import Polygon, Wedge

        x, y, yaw = (float(v) for v in pose)
        c, s = math.cos(yaw), math.sin(yaw)
        hx, hy = LENGTH_M / 2, WIDTH_M / 2
        body = [(x + c * dx - s * dy, y + s * dx + c * dy) for dx, dy in
                ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))]  # fmt: skip
        ax.add_patch(Polygon(body, closed=True, fc="tab:red", ec="k", lw=0.6, zorder=6))
        half = SONAR_BEAM_DEG / 2
        for k, ((mx, my, heading), reading) in enumerate(zip(self.mounts, sonar_m, strict=True)):
            sx = x + (c * mx - s * my) / 1000
            sy = y + (s * mx + c * my) / 1000
            direction = math.degrees(yaw) + heading
            near = self.near_m is not None and reading < self.near_m
            colour = "tab:red" if near else "tab:cyan"
            ax.add_patch(
                Wedge((sx, sy), float(reading), direction - half, direction + half,
                      fc=colour, ec=colour, alpha=0.3, lw=0.5, zorder=5)
            )  # fmt: skip
            tip = min(float(reading), 2.0)  # the number at the cone's end, or 2 m out
            rad = math.radians(direction)
            ax.text(sx + tip * math.cos(rad), sy + tip * math.sin(rad), str(k),
                    fontsize=7, ha="center", va="center", zorder=7)  # fmt: skip


# ---------------------------------------------------------------------- the run
def open_writer(path: Path, fmt: str, fps: int) -> Any:
    """An imageio writer that takes frames one at a time (libx264 MP4, or a looping GIF)."""
    import imageio.v2 as imageio

    if fmt == "mp4":
        return imageio.get_writer(
            path, format="FFMPEG", mode="I", fps=fps, codec="libx264", pixelformat="yuv420p",
            macro_block_size=2, ffmpeg_log_level="error",
        )  # fmt: skip
    return imageio.get_writer(path, mode="I", duration=1000.0 / fps, loop=0)


def record_video(start: Start, args: Args, out: Path) -> dict[str, Any]:
    """Drive ``args.cycles`` cycles and write the video and its files into ``out``."""
    from tqdm import tqdm

    config, seed = start.config, start.seed
    dpi = args.dpi or DEFAULT_DPI[args.format]
    window = max(1, round(args.raster_seconds / WanderConfig.cycle_s))
    seed_everything(seed)
    env = PeoplebotWanderEnv(config.env)
    video = out / f"run.{args.format}"
    partial = out / f"run.partial.{args.format}"  # renamed once complete
    frames = crashes = 0
    total_reward = 0.0
    try:
        controller = make_controller(config, seed)
        if start.network is not None:
            controller.network = start.network
        network = controller.network
        first_cycle = network.cycle
        monitor = SpikeMonitor(capacity=window)
        rates = RateMonitor(window=args.every)
        painter = FramePainter(config, network, dpi, args.view_m, window)
        obs, info = env.reset(seed=seed)
        poses = np.zeros((args.cycles + 1, 3))
        poses[0] = info["pose"]
        crash_xy: list[tuple[float, float]] = []
        reward = 0.0
        writer = open_writer(partial, args.format, args.fps)
        bar = tqdm(total=args.cycles, unit="cycle", disable=args.no_progress, file=sys.stderr)
        try:
            for t in range(1, args.cycles + 1):
                action = controller.step(obs, reward)
                obs, reward, _, _, info = env.step(action)
                network = controller.network
                monitor.record(network)
                rates.record(network)
                poses[t] = info["pose"]
                total_reward += reward
                if info["crash"]:
                    crash_xy.append(info["pose"][:2])
                if t % args.every == 0 or t == args.cycles:
                    title = (
                        f"seed {seed}, {start.source}: cycle {t} of {args.cycles} "
                        f"({t * WanderConfig.cycle_s:.1f} s), network cycle {network.cycle}, "
                        f"reward {reward:+.2f}, crashes {len(crash_xy)}"
                    )
                    crashes_arr = np.array(crash_xy, dtype=float).reshape(-1, 2)
                    frame = painter.draw(
                        network, monitor, rates, poses[: t + 1], crashes_arr, obs, title
                    )
                    writer.append_data(frame)
                    frames += 1
                bar.update()
        finally:
            bar.close()
            writer.close()
        os.replace(partial, video)
        crashes = len(crash_xy)
        painter.fig.savefig(out / "last_frame.png")
        growsnn_torch.save(network, out / "network.safetensors")
    finally:
        env.close()
        partial.unlink(missing_ok=True)
    s = network.summary()
    return {
        "video": video.name,
        "format": args.format,
        "frames": frames,
        "fps": args.fps,
        "every": args.every,
        "cycles": args.cycles,
        "seed": seed,
        "source": start.source,
        "network_cycles": [first_cycle, network.cycle],
        "crashes": crashes,
        "total_reward": total_reward,
        "final_pose": poses[-1].tolist(),
        "network": dataclasses.asdict(s),
        "config_hash": config.config_hash(),
        "config": config.to_dict(),
    }


def plan_doc(start: Start, args: Args, uri: str | None) -> dict[str, Any]:
    """What ``--dry-run`` prints: the run's full configuration (stored form), its seed and
    source, the frames it will draw, where the files and the tracking go, and the flags."""
    return {
        "script": "video.py",
        "config": start.config.to_dict(),
        "config_hash": start.config.config_hash(),
        "seed": start.seed,
        "source": start.source,
        "frames": math.ceil(args.cycles / args.every),  # and one at the last cycle
        "video": str(args.out / f"run.{args.format}"),
        "tracking": None if uri is None else {"uri": uri, "experiment": "video"},
        "args": cli.args_dict(args),
    }


def plan_lines(doc: dict[str, Any]) -> list[str]:
    """The plan in a few lines (before the run, and with ``--dry-run``)."""
    net = "a new network" if doc["source"] == "live" else f"the network of {doc['source']}"
    track = doc["tracking"]
    head = f"video.py: one run of {doc['config']['cycles']} cycles, seed {doc['seed']}"
    return [
        f"{head}, from {net}",
        f"  {doc['frames']} frames into {doc['video']}",
        "  tracking: off (--no-mlflow)"
        if track is None
        else f"  tracking: MLflow {track['uri']}, experiment 'video'",
    ]


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser, args = cli.parse_args(Args, argv, "video.py", __doc__)
    start = resolve_start(parser, args)
    uri = cli.tracking_target(args, "video.py")
    doc = plan_doc(start, args, uri)
    if args.dry_run:
        print(json.dumps(doc, indent=1, allow_nan=False))
        print("\n".join(plan_lines(doc)), file=sys.stderr)
        raise SystemExit(0)
    print("\n".join(plan_lines(doc)), file=sys.stderr, flush=True)
    tracker = cli.open_tracker(args, "video", paper="Sect. 6 (a watched run)")
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    with tracker:
        tracker.start(
            start.config,
            cli.args_dict(args),
            run_name=f"video seed {start.seed}",
            tags={"source": start.source, "seed": str(start.seed)},
        )
        files = ["video.json", "last_frame.png", "network.safetensors"]
        if start.network is not None:  # saved before it drives on (and changes)
            growsnn_torch.save(start.network, out / "start_network.safetensors")
            files.append("start_network.safetensors")
        summary = record_video(start, args, out)
        write_json(out / "video.json", summary)
        tracker.log_artifacts([out / summary["video"], *(out / f for f in files)])
        tracker.log_summary(
            {"frames": summary["frames"], "crashes": summary["crashes"],
             "total_reward": summary["total_reward"]}
        )  # fmt: skip
    print(f"{out / summary['video']}: {summary['frames']} frames of {summary['cycles']} cycles")
    return summary


if __name__ == "__main__":
    main()
