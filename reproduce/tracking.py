"""MLflow tracking of reproductions: one experiment per script, a parent run per reproduction,
one nested run per (config, seed). How to read them in the UI: docs/mlflow.md.

* Where: ``MLFLOW_TRACKING_URI`` if set, else MLflow's embedded local store in the working
  directory, ``sqlite:///mlflow.db``, with artifacts in ``./mlartifacts/<experiment>/<run id>``
  (for any sqlite store: ``mlartifacts/`` beside the database file). Open the UI with
  ``mlflow ui --backend-store-uri sqlite:///mlflow.db``.
* Experiment: tagged ``mlflow.experimentKind`` = ``custom_model_development`` (MLflow 3's
  value for model training, :data:`EXPERIMENT_KIND`), so that the UI opens on its runs.
* Once per reproduction: a parent run is found again by its tag ``reproduction_key``
  (:func:`reproduction_key`), finished or not, and a nested run by its tags ``config_hash``
  and ``seed``; running a command again logs nothing twice.
* Every run: MLflow's standard tags (``mlflow.user``, ``mlflow.source.name``,
  ``mlflow.source.type``, ``mlflow.source.git.commit``: :func:`standard_tags`).
* Parent run: params = the full resolved base configuration (flattened keys such as
  ``network.eta_a``) and the script's arguments (``args.*``); tags = git commit, paper figure or
  table, config hash; metrics = the summary (e.g. Table 1's row averages), names made by
  :func:`metric_name`; artifacts = the figures and table files.
* Nested run (tag ``mlflow.parentRunId``): params = its full config and seed; tags = seed,
  config hash, controller, git commit, paper reference; metrics, logged in batches
  (``MlflowClient.log_batch``, full batches of 1000) every ``stride`` cycles:
  ``reward_smoothed``, ``speed_mm_s`` (mean |v| over the stride); ``crashes`` (cumulative) and
  the network size (``neurons``, ``excitatory_axons``, ``excitatory_dendrites``,
  ``inhibitory_axons_local``, ``inhibitory_axons_learned``) on the same stride but only where
  they change (see :class:`_StepSeries`); the run's Table 1 values (``table1.*``) at the last cycle;
  artifacts = ``network.safetensors``, ``network.png``, ``events.jsonl``, ``trajectory.png``,
  ``run.json``.
* A nested run of something else than a closed-loop run (one NEAT seed: reproduce/evolution.py)
  is a :class:`NestedRun`, logged by :meth:`Tracker.log_nested`: params = its configuration
  (any :class:`TrackedConfig`) and seed, tags as above, metrics at its own steps (a NEAT seed's
  generations), its files as artifacts.

Everything is logged from the parent process (workers only compute and store), so a sqlite
store never sees two writers. :class:`MlflowReporter` is a :class:`reproduce.runner.Reporter`:
it logs a live run when passed to ``run_one`` and a finished one through ``runner.replay``.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import logging
import math
import os
import re
import shutil
import tempfile
import time
import unicodedata
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

import growsnn_torch

from .config import ExperimentConfig, flatten
from .curves import SMOOTH_WINDOW
from .gitinfo import git_commit, git_dirty
from .plots import import_matplotlib
from .runner import TABLE1_ROWS, Reporter, RunRecords, RunResult, replay

DEFAULT_TRACKING_URI = "sqlite:///mlflow.db"
#: The experiment tag MLflow 3's UI reads to choose an experiment's first page, and its value
#: for model training (the other main kind, ``genai_development``, opens on a tracing wizard).
EXPERIMENT_KIND_TAG = "mlflow.experimentKind"
EXPERIMENT_KIND = "custom_model_development"
#: Metric points per nested run and metric (the stride is derived from the run length).
METRIC_POINTS = 500
#: MLflow's limit of metrics in one ``log_batch`` call.
MAX_METRICS_PER_BATCH = 1000
_SIZE_METRICS = (
    "neurons",
    "excitatory_axons",
    "excitatory_dendrites",
    "inhibitory_axons_local",
    "inhibitory_axons_learned",
)


class TrackedConfig(Protocol):
    """What a run is configured by, as tracking sees it: its full stored form (the params)
    and the hash that names it. :class:`reproduce.config.ExperimentConfig` is one; a NEAT
    run's configuration (reproduce/evolution.py) another."""

    def to_dict(self) -> dict[str, Any]: ...

    def config_hash(self) -> str: ...


@dataclass
class NestedRun:
    """A nested run that is not one closed-loop run of :mod:`reproduce.runner` (one NEAT
    seed, say): its configuration and seed (params, and with them its identity under the
    parent), tags, metric points ``(name, value, step)`` and files to attach."""

    name: str
    config: TrackedConfig
    seed: int
    tags: Mapping[str, str] = field(default_factory=dict)
    metrics: Sequence[tuple[str, float, int]] = ()
    artifacts: Sequence[Path] = ()


def tracking_uri(uri: str | None = None) -> str:
    """``uri``, else ``MLFLOW_TRACKING_URI``, else the local store ``mlflow.db`` in the working
    directory. A relative sqlite path is made absolute here: MLflow caches one store per URI
    string, so a relative one would keep writing into the first working directory it saw."""
    chosen = uri or os.environ.get("MLFLOW_TRACKING_URI") or DEFAULT_TRACKING_URI
    prefix = "sqlite:///"
    if chosen.startswith(prefix) and not chosen[len(prefix) :].startswith("/"):
        chosen = prefix + str(Path(chosen[len(prefix) :]).resolve())
    return chosen


class TrackingUnavailable(Exception):
    """The tracking store cannot be used (a server that does not answer, a path that cannot
    be written); the message is one line naming the URI."""


#: Seconds :func:`probe` waits for a tracking server's answer.
PROBE_TIMEOUT_S = 3.0


def probe(uri: str | None = None, timeout: float = PROBE_TIMEOUT_S) -> str:
    """The tracking URI (:func:`tracking_uri`), checked before any run: a server (http,
    https) must answer ``GET /health`` within ``timeout`` seconds (any HTTP answer counts:
    the server is there); a sqlite database or a file store must lie in a folder that can be
    made and written. Other stores (databricks, databases) are not probed. Raises
    :class:`TrackingUnavailable`; writes nothing. MLflow's own client would instead retry a
    dead server for minutes before failing with a long traceback."""
    import urllib.error
    import urllib.parse
    import urllib.request

    from .store import folder_problem

    chosen = tracking_uri(uri)
    try:
        parsed = urllib.parse.urlparse(chosen)
    except ValueError as exc:
        raise TrackingUnavailable(f"MLflow tracking URI {chosen}: {exc}") from None
    scheme = parsed.scheme.lower()
    if scheme in ("http", "https"):
        codes = []
        for endpoint in ("health", "api/2.0/mlflow/experiments/search?max_results=1"):
            try:
                with urllib.request.urlopen(f"{chosen.rstrip('/')}/{endpoint}", timeout=timeout):
                    return chosen
            except urllib.error.HTTPError as exc:
                if exc.code in (401, 403):  # an MLflow server asking for the client's login
                    return chosen
                codes.append(str(exc.code))
            except (OSError, ValueError) as exc:
                reason = getattr(exc, "reason", exc)
                raise TrackingUnavailable(
                    f"MLflow tracking server {chosen} does not answer within {timeout:g} s "
                    f"({reason})"
                ) from None
        raise TrackingUnavailable(
            f"MLflow tracking server {chosen} answers HTTP {codes[0]} at /health and "
            f"{codes[1]} at its REST API: not an MLflow server?"
        )
    if scheme == "sqlite":
        path = Path(chosen[len("sqlite:///") :]) if chosen.startswith("sqlite:///") else None
        if path is None or str(path) == ":memory:":
            return chosen
        if path.exists() and not _writable_sqlite(path):
            raise TrackingUnavailable(f"MLflow tracking URI {chosen}: not a writable sqlite file")
        problem = folder_problem(path.parent)
    elif scheme in ("", "file"):
        path = Path(urllib.parse.unquote(parsed.path) if scheme else chosen)
        problem = folder_problem(path)
    else:
        return chosen
    if problem is not None:
        folder = path.parent if scheme == "sqlite" else path
        raise TrackingUnavailable(f"MLflow tracking URI {chosen}: {folder} {problem}")
    return chosen


def _writable_sqlite(path: Path) -> bool:
    if not (path.is_file() and os.access(path, os.R_OK | os.W_OK)):
        return False
    with path.open("rb") as fh:
        head = fh.read(16)
    return head in (b"", b"SQLite format 3\0")


def experiment_name(default: str, chosen: str | None = None) -> str:
    """The MLflow experiment of a script: ``chosen`` (its ``--experiment``), else
    ``MLFLOW_EXPERIMENT_NAME``, else ``default`` (the script's name)."""
    return chosen or os.environ.get("MLFLOW_EXPERIMENT_NAME") or default


def artifact_location(uri: str, experiment: str) -> str | None:
    """For a sqlite store: ``mlartifacts/<experiment>/`` beside the database file (a file URI);
    for a server (http/https) or any other store: None, the server decides."""
    if not uri.startswith("sqlite:///"):
        return None
    db = Path(uri[len("sqlite:///") :])
    return (db.resolve().parent / "mlartifacts" / experiment).as_uri()


def create_sqlite_store(uri: str) -> None:
    """Create a new sqlite store atomically: MLflow builds its tables in a temporary file
    beside the database, which is then linked into place. MLflow's own creation is a series
    of migrations; a process killed half way left a database that every later start refused
    ("table ... already exists"). Leftovers of such a killed creation are removed. Two
    processes that create the same store at once (two notebooks, or two scripts in one
    folder) both build one; the first to link it wins and the other's is dropped. A rename
    would have replaced the winner's database under its open connections, whose next write
    then fails ("attempt to write a readonly database", sqlite's DBMOVED)."""
    prefix = "sqlite:///"
    if not uri.startswith(prefix):
        return
    db = Path(uri[len(prefix) :])
    if db.exists():
        return
    from mlflow import MlflowClient

    db.parent.mkdir(parents=True, exist_ok=True)
    stem = f".{db.name}."
    for old in db.parent.glob(f"{stem}*.creating"):
        if not _alive(old.name[len(stem) :].split(".")[0]):  # left by a killed process
            old.unlink(missing_ok=True)
    tmp = db.parent / f"{stem}{os.getpid()}.{os.urandom(4).hex()}.creating"
    with _quiet_logger("mlflow.store.db.utils"):  # "Creating initial MLflow database tables..."
        MlflowClient(tracking_uri=prefix + str(tmp)).search_experiments(max_results=1)
    try:
        os.link(tmp, db)  # atomic, and never replaces an existing file
    except FileExistsError:
        pass  # another process created the store first: use its
    except OSError:  # a file system without hard links: a rename, if nobody was first
        if not db.exists():
            os.replace(tmp, db)
    finally:
        tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def _quiet_logger(name: str, level: int = logging.WARNING) -> Iterator[None]:
    logger = logging.getLogger(name)
    old = logger.level
    logger.setLevel(max(level, old))
    try:
        yield
    finally:
        logger.setLevel(old)


def terminate(client: Any, run_id: str, status: str = "FINISHED") -> None:
    """End a run without MLflow's two "View run ... / View experiment ..." lines on stdout
    (printed for a tracking server; a reproduction ends dozens of runs): its own switch
    ``MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT``, set for this call unless the user set it."""
    key = "MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT"
    if key in os.environ:
        client.set_terminated(run_id, status)
        return
    os.environ[key] = "true"
    try:
        client.set_terminated(run_id, status)
    finally:
        os.environ.pop(key, None)


@functools.cache
def _context_tags() -> dict[str, str]:
    from mlflow.tracking.context.registry import resolve_tags
    from mlflow.utils import mlflow_tags as t

    keep = (t.MLFLOW_USER, t.MLFLOW_SOURCE_NAME, t.MLFLOW_SOURCE_TYPE)
    return {k: v for k, v in resolve_tags().items() if k in keep}


def standard_tags() -> dict[str, str]:
    """MLflow's standard run tags, which :class:`MlflowClient` (unlike ``mlflow.start_run``)
    does not add: ``mlflow.user``, ``mlflow.source.name`` (the script), ``mlflow.source.type``
    (as MLflow resolves them) and ``mlflow.source.git.commit`` (this package's checkout, also
    as the project's own tag ``git_commit``)."""
    commit = git_commit()
    return {**_context_tags(), "mlflow.source.git.commit": commit, "git_commit": commit}


def _alive(pid: str) -> bool:
    try:
        os.kill(int(pid), 0)
    except (ValueError, ProcessLookupError):
        return False
    except PermissionError:
        return True
    return True


def param_items(values: Mapping[str, Any]) -> list[tuple[str, str]]:
    """MLflow params: JSON text of each value (strings as they are), cut to MLflow's limit."""
    from mlflow.utils.validation import MAX_PARAM_VAL_LENGTH

    out = []
    for key, value in values.items():
        text = value if isinstance(value, str) else json.dumps(value)
        if len(text) > MAX_PARAM_VAL_LENGTH:
            text = text[: MAX_PARAM_VAL_LENGTH - 3] + "..."
        out.append((key, text))
    return out


def _chunks(items: list[Any], size: int) -> Iterable[list[Any]]:
    for i in range(0, len(items), size):
        yield items[i : i + size]


class _Logger:
    """Shared batching helpers around one MlflowClient."""

    def __init__(self, client: Any) -> None:
        self.client = client

    def log_params(self, run_id: str, values: Mapping[str, Any]) -> None:
        from mlflow.entities import Param

        params = [Param(k, v) for k, v in param_items(values)]
        for chunk in _chunks(params, 100):
            self.client.log_batch(run_id, params=chunk)

    def log_metrics(self, run_id: str, points: list[tuple[str, float, int]]) -> None:
        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        metrics = [Metric(k, float(v), now, int(step)) for k, v, step in points if _finite(v)]
        for chunk in _chunks(metrics, MAX_METRICS_PER_BATCH):
            self.client.log_batch(run_id, metrics=chunk)


def _finite(v: Any) -> bool:
    return v is not None and not isinstance(v, bool | str) and math.isfinite(float(v))


class _StepSeries:
    """A piecewise-constant metric (a network-size count, the cumulative crashes), sampled on
    the stride: of each flat
    stretch only the first and the last point are sent. Joined by straight lines, as MLflow's
    charts do, the sent points draw the same line as all of them; the value at a step not
    sent is the one of the sent step before it. Sizes stay flat for hundreds of strides, so
    this sends ~400 of a 20000-cycle run's 2500 size points."""

    def __init__(self) -> None:
        self.value: Any = None  # the last value sent
        self.pending: tuple[Any, int] | None = None  # a later point of that value, not sent

    def add(self, value: Any, cycle: int) -> list[tuple[Any, int]]:
        """The points to send now for ``value`` at ``cycle``."""
        if self.value is not None and value == self.value:
            self.pending = (value, cycle)
            return []
        out = [self.pending] if self.pending is not None else []
        self.value, self.pending = value, None
        return [*out, (value, cycle)]

    def held(self) -> list[tuple[Any, int]]:
        """At the run's end: the newest point, if it was not sent."""
        out = [self.pending] if self.pending is not None else []
        self.pending = None
        return out


class MlflowReporter(Reporter, _Logger):
    """Logs one run as an MLflow run (nested under ``parent_run_id`` if given)."""

    def __init__(
        self,
        client: Any,
        experiment_id: str,
        parent_run_id: str | None = None,
        tags: Mapping[str, str] | None = None,
        stride: int | None = None,
        window: int = SMOOTH_WINDOW,
        run_name: str | None = None,
    ) -> None:
        _Logger.__init__(self, client)
        self.experiment_id = experiment_id
        self.parent_run_id = parent_run_id
        self.tags = dict(tags or {})
        self.run_name = run_name
        self.stride = stride
        self.window = window
        self.run_id: str | None = None
        self._buffer: list[tuple[str, float, int]] = []
        self._sizes: dict[str, _StepSeries] = {}
        self._crashes = _StepSeries()
        self._every = 1
        self._step = 1
        self._network = False
        import_matplotlib()  # the artifacts' figures: a one-time import, not in a hook

    def on_run_start(self, config: ExperimentConfig, seed: int) -> None:
        tags = {
            **standard_tags(),
            "seed": str(seed),
            "config_hash": config.config_hash(),
            "controller": config.controller,
            "reward": config.env.reward,
            **self.tags,
        }
        if self.parent_run_id:
            tags["mlflow.parentRunId"] = self.parent_run_id
        name = self.run_name or f"{config.controller}-{config.env.reward}-seed{seed}"
        run = self.client.create_run(self.experiment_id, tags=tags, run_name=name)
        self.run_id = run.info.run_id
        self.log_params(self.run_id, {**flatten(config.to_dict()), "seed": seed})
        self._every = config.record_every
        self._network = config.controller == "growsnn"
        self._step = self.stride or max(1, math.ceil(config.cycles / METRIC_POINTS))
        self._buffer = []
        self._sizes = {m: _StepSeries() for m in _SIZE_METRICS}
        self._crashes = _StepSeries()

    def on_cycle_block(self, records: RunRecords, start: int, end: int) -> None:
        step = self._step
        first = (start // step + 1) * step  # first logged cycle number in (start, end]
        cycles = np.arange(first, end + 1, step)
        if not cycles.size:
            return
        c = records.cycle
        lo = max(0, first - max(self.window, step))
        cum_r = np.concatenate([[0.0], np.cumsum(c["reward"][lo:end])])
        cum_v = np.concatenate([[0.0], np.cumsum(np.abs(c["speed_mm_s"][lo:end]))])
        crashes_before = int(c["crash"][:lo].sum())
        cum_c = crashes_before + np.concatenate([[0], np.cumsum(c["crash"][lo:end])])
        for cyc in cycles.tolist():
            i = cyc - lo
            w = min(self.window, cyc)
            s = min(step, cyc)
            self._buffer += [
                ("reward_smoothed", (cum_r[i] - cum_r[i - w]) / w, cyc),
                ("speed_mm_s", (cum_v[i] - cum_v[i - s]) / s, cyc),
            ]
            self._buffer += [("crashes", v, at) for v, at in self._crashes.add(cum_c[i], cyc)]
            k = cyc // self._every - 1
            if self._network and 0 <= k < len(records.size["size_cycle"]):
                for m, series in self._sizes.items():
                    self._buffer += [(m, v, at) for v, at in series.add(records.size[m][k], cyc)]
        self._flush(full_batches_only=True)

    def _flush(self, full_batches_only: bool = False) -> None:
        """Send the buffered points; with ``full_batches_only``, only whole batches of
        :data:`MAX_METRICS_PER_BATCH` (each ``log_batch`` is a database transaction)."""
        n = len(self._buffer)
        if full_batches_only:
            n -= n % MAX_METRICS_PER_BATCH
        if n and self.run_id:
            self.log_metrics(self.run_id, self._buffer[:n])
        self._buffer = self._buffer[n:]

    def on_run_end(self, result: RunResult) -> None:
        assert self.run_id is not None, "on_run_end before on_run_start"
        cycles = result.config.cycles
        t1 = {f"table1.{k}": result.table1[k] for k in TABLE1_ROWS}
        t1 |= {f"table1.{k}": v for k, v in result.table1["extra"].items()}
        for m, series in [*self._sizes.items(), ("crashes", self._crashes)]:
            self._buffer += [(m, v, at) for v, at in series.held()]
        self._buffer += [(k, float(v), cycles) for k, v in t1.items() if _finite(v)]
        self._buffer.append(("wall_s", result.wall_s, cycles))
        self._flush()
        with tempfile.TemporaryDirectory() as tmp:
            stage_run_artifacts(result, Path(tmp))
            self.client.log_artifacts(self.run_id, tmp)
        terminate(self.client, self.run_id, "FINISHED")


def stage_run_artifacts(result: RunResult, folder: Path) -> list[Path]:
    """Write one run's artifacts into ``folder`` under their MLflow names."""
    from .plots import plot_network, plot_trajectory

    out = []
    if result.network is not None:
        ckpt = folder / "network.safetensors"
        if "network" in result.files:
            shutil.copyfile(result.files["network"], ckpt)
        else:
            growsnn_torch.save(result.network, ckpt)
        out.append(ckpt)
        plot_network(result.network, folder / "network.png")
        out.append(folder / "network.png")
    events = folder / "events.jsonl"
    events.write_text("".join(json.dumps(e) + "\n" for e in result.events), encoding="utf-8")
    plot_trajectory(result, folder / "trajectory.png")
    run_json = folder / "run.json"
    doc = {
        "seed": result.seed,
        "table1": result.table1,
        "wall_s": result.wall_s,
        "config_hash": result.config.config_hash(),
        "config": result.config.to_dict(),
    }
    run_json.write_text(json.dumps(doc, indent=1), encoding="utf-8")
    return out + [events, folder / "trajectory.png", run_json]


class Tracker(_Logger):
    """One reproduction in MLflow: use as a context manager around the parent run.

    ::

        with Tracker("table1", paper="Table 1") as tr:
            tr.start(config, args, run_name="table1-50x20000", key=key)
            for result in results:
                tr.log_result(result, tags={"variant": "growsnn"})
            tr.log_summary({"total_reward.avg": 4014.0})
            tr.log_artifacts([out / "table1.json"])

    ``experiment``: the MLflow experiment (created, tagged :data:`EXPERIMENT_KIND`, if it is
    new); ``source``: the script the runs come from, the first word of the nested runs' names
    (default ``experiment``); ``run_name``: the parent run's name instead of the one
    :meth:`start` is given; ``announce``: print one line at the end saying where the runs went.
    """

    def __init__(
        self,
        experiment: str,
        paper: str,
        uri: str | None = None,
        *,
        source: str | None = None,
        run_name: str | None = None,
        announce: bool = False,
    ) -> None:
        from mlflow import MlflowClient

        self.uri = tracking_uri(uri)
        create_sqlite_store(self.uri)
        super().__init__(MlflowClient(tracking_uri=self.uri))
        self.paper = paper
        self.experiment = experiment
        self.source = source or experiment
        self.run_name = run_name
        self.announce = announce
        found = self.client.get_experiment_by_name(experiment)
        if found is None:
            self.experiment_id = self.client.create_experiment(
                experiment,
                artifact_location=artifact_location(self.uri, experiment),
                tags={EXPERIMENT_KIND_TAG: EXPERIMENT_KIND},
            )
        else:
            self.experiment_id = found.experiment_id
            if EXPERIMENT_KIND_TAG not in found.tags:  # made by an older version of this code
                self.client.set_experiment_tag(
                    self.experiment_id, EXPERIMENT_KIND_TAG, EXPERIMENT_KIND
                )
        self.parent_run_id: str | None = None
        self.parent_name: str | None = None
        self.reused = False
        """Whether :meth:`start` found the parent run of an earlier invocation."""
        self._logged: dict[tuple[str, str], str] = {}
        """(config hash, seed) -> its FINISHED nested run under the parent."""
        self._new = 0

    def __enter__(self) -> Tracker:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if self.parent_run_id is None:
            return
        terminate(self.client, self.parent_run_id, "FAILED" if exc_type else "FINISHED")
        if self.announce and exc_type is None:
            print(self.where())

    def where(self) -> str:
        """One line: the parent run, how many nested runs it holds, and the address of the
        experiment's runs in the UI. ``workflowType=machine_learning`` in it: MLflow 3.18's
        UI opens every experiment on its GenAI pages until that is chosen (the sidebar's
        "Model training" switch, or this URL parameter)."""
        assert self.parent_run_id is not None, "start() first"
        runs = f"{len(self._logged)} nested runs ({self._new} logged now)"
        head = f"MLflow: parent run {self.parent_name!r}, {runs}, experiment {self.experiment!r}"
        page = f"#/experiments/{self.experiment_id}/runs?workflowType=machine_learning"
        if self.uri.startswith(("http://", "https://")):
            return f"{head}: {self.uri.rstrip('/')}/{page}"
        return (
            f"{head} in {self.uri}; see them: mlflow ui --backend-store-uri {self.uri}, "
            f"then http://127.0.0.1:5000/{page}"
        )

    def start(
        self,
        config: TrackedConfig,
        args: Mapping[str, Any],
        run_name: str | None = None,
        tags: Mapping[str, str] | None = None,
        key: str | None = None,
    ) -> str:
        """Create the parent run: params = full config + ``args.*``; tags as in the module doc.
        Its name: the tracker's ``run_name`` if given, else ``run_name`` followed by the
        ``--set`` overrides in ``args["set"]`` (so that two ablations are told apart).

        ``key`` names the reproduction (:func:`reproduction_key`: the jobs and the output
        folder). If a parent run with this key exists, finished or not (the command ran
        before, or was killed, or failed), it is used again instead: set RUNNING, its params
        kept, its FINISHED nested runs kept (:meth:`log_result` does not log them twice) and
        its other nested runs (cut short while being logged) marked FAILED."""
        overrides = [str(s) for s in args.get("set") or ()]
        name = self.run_name or " ".join([run_name or self.source, *overrides])
        self.parent_name = name
        if key is not None and self._reuse(key):
            assert self.parent_run_id is not None
            return self.parent_run_id
        all_tags = {
            **standard_tags(),
            "paper": self.paper,
            "git_dirty": git_dirty(),
            "config_hash": config.config_hash(),
            "role": "reproduction",
            **({"reproduction_key": key} if key is not None else {}),
            **(tags or {}),
        }
        run = self.client.create_run(self.experiment_id, tags=all_tags, run_name=name)
        self.parent_run_id = run.info.run_id
        params = flatten(config.to_dict()) | {f"args.{k}": v for k, v in args.items()}
        self.log_params(self.parent_run_id, params)
        return self.parent_run_id

    def _reuse(self, key: str) -> bool:
        found = self.client.search_runs(
            [self.experiment_id],
            filter_string=f"tags.reproduction_key = '{key}'",
            order_by=["attributes.start_time DESC"],
        )
        if not found:
            return False
        parent = found[0]  # the newest, if an older version of this code made twins
        self.parent_run_id = parent.info.run_id
        self.reused = True
        self.client.update_run(
            self.parent_run_id, status="RUNNING", name=self.run_name or parent.info.run_name
        )
        self.parent_name = self.run_name or parent.info.run_name
        attempts = int(parent.data.tags.get("attempts", "1")) + 1
        self.client.set_tag(self.parent_run_id, "attempts", str(attempts))
        children = self.client.search_runs(
            [self.experiment_id],
            filter_string=f"tags.mlflow.parentRunId = '{self.parent_run_id}'",
            max_results=50_000,
        )
        for child in children:
            t = child.data.tags
            if child.info.status == "FINISHED":
                self._logged[(t.get("config_hash", ""), t.get("seed", ""))] = child.info.run_id
            elif child.info.status != "FAILED":
                self.client.set_tag(child.info.run_id, "cut_short", "true")
                terminate(self.client, child.info.run_id, "FAILED")
        return True

    def log_result(self, result: RunResult, tags: Mapping[str, str] | None = None) -> str:
        """Log a finished run as a nested run of the parent; returns its run id. A run the
        parent already holds as FINISHED (same config hash and seed) is not logged again.
        Its name: ``<source> <variant tag, else controller> seed<seed>``."""
        assert self.parent_run_id is not None, "start() first"
        job = (result.config.config_hash(), str(result.seed))
        done = self._logged.get(job)
        if done is not None:
            return done
        tags = {"paper": self.paper, "controller": result.config.controller, **(tags or {})}
        variant = tags.get("variant", result.config.controller)
        reporter = MlflowReporter(
            self.client,
            self.experiment_id,
            self.parent_run_id,
            tags=tags,
            run_name=f"{self.source} {variant} seed{result.seed}",
        )
        replay(result, [reporter])
        assert reporter.run_id is not None
        self._logged[job] = reporter.run_id
        self._new += 1
        return reporter.run_id

    def log_nested(self, run: NestedRun) -> str:
        """Log ``run`` as a nested run of the parent; returns its run id. As
        :meth:`log_result`, a run the parent already holds as FINISHED (same config hash and
        seed) is not logged again. Params: its full config (flattened) and seed; tags: the
        standard ones, seed, config hash, paper and ``run.tags``."""
        assert self.parent_run_id is not None, "start() first"
        job = (run.config.config_hash(), str(run.seed))
        done = self._logged.get(job)
        if done is not None:
            return done
        tags = {
            **standard_tags(),
            "seed": str(run.seed),
            "config_hash": job[0],
            "paper": self.paper,
            **run.tags,
            "mlflow.parentRunId": self.parent_run_id,
        }
        created = self.client.create_run(self.experiment_id, tags=tags, run_name=run.name)
        run_id = created.info.run_id
        self.log_params(run_id, {**flatten(run.config.to_dict()), "seed": run.seed})
        self.log_metrics(run_id, list(run.metrics))
        for path in run.artifacts:
            self.client.log_artifact(run_id, str(path))
        terminate(self.client, run_id, "FINISHED")
        self._logged[job] = run_id
        self._new += 1
        return run_id

    def log_summary(self, values: Mapping[str, float | None]) -> None:
        """Summary metrics of the parent run (step 0), named by :func:`metric_name`; None
        and non-finite values are skipped, and so are values the (reused) parent already
        holds, so that a rerun adds no second point to their histories."""
        assert self.parent_run_id is not None, "start() first"
        names: dict[str, str] = {}
        for key in values:
            name = metric_name(key)
            if names.setdefault(name, key) != key:
                raise ValueError(f"metrics {names[name]!r} and {key!r} both map to {name!r}")
        held = self.client.get_run(self.parent_run_id).data.metrics if self.reused else {}
        points = []
        for name, key in names.items():
            value = values[key]
            if _finite(value) and held.get(name) != float(value):
                points.append((name, float(value), 0))
        self.log_metrics(self.parent_run_id, points)

    def log_artifacts(self, paths: Iterable[Path], artifact_path: str | None = None) -> None:
        assert self.parent_run_id is not None, "start() first"
        for p in paths:
            self.client.log_artifact(self.parent_run_id, str(p), artifact_path)


def reproduction_key(experiment: str, jobs: Iterable[tuple[TrackedConfig, int]], out: Any) -> str:
    """What makes two invocations the same reproduction: the experiment, the (config hash,
    seed) of every job, and the output folder (resolved). Workers, executor, progress and
    checkpoint flags do not change the results, so they are not part of it."""
    doc = {
        "experiment": experiment,
        "jobs": [[c.config_hash(), s] for c, s in jobs],
        "out": str(Path(out).resolve()),
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:32]


def metric_name(name: str) -> str:
    """``name`` as an MLflow metric name without spaces or punctuation, a stable mapping: in
    each dot-separated part, a non-ASCII letter becomes its name (``θ`` → ``theta``), every
    run of other characters than ASCII letters, digits and ``_`` one ``_``, with none at the
    part's ends; empty parts are dropped. ``late_reward.Run 1 (run1).mean`` →
    ``late_reward.Run_1_run1.mean``; ``eta_a=0.02, reward=run1`` → ``eta_a_0.02_reward_run1``."""
    parts = []
    for part in name.split("."):
        text = "".join(_ascii_letter(ch) for ch in part)
        text = re.sub(r"[^0-9A-Za-z_]+", "_", text).strip("_")
        if text:
            parts.append(text)
    return ".".join(parts)


def _ascii_letter(ch: str) -> str:
    if ch.isascii() or not ch.isalpha():
        return ch
    return unicodedata.name(ch, "_").split()[-1].lower()


__all__ = [
    "DEFAULT_TRACKING_URI",
    "EXPERIMENT_KIND",
    "EXPERIMENT_KIND_TAG",
    "METRIC_POINTS",
    "MlflowReporter",
    "NestedRun",
    "PROBE_TIMEOUT_S",
    "TrackedConfig",
    "Tracker",
    "TrackingUnavailable",
    "artifact_location",
    "create_sqlite_store",
    "experiment_name",
    "git_dirty",
    "metric_name",
    "param_items",
    "probe",
    "reproduction_key",
    "stage_run_artifacts",
    "standard_tags",
    "terminate",
    "tracking_uri",
]
