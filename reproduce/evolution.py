"""NEAT genomes driving the robot: the offline evolution that the paper sets its online growth
against (Sect. 2: evolutionary methods need many evaluations, each a robot lifetime), on the
same task. docs/reproduce.md, "NEAT against growth".

* :class:`EvolutionConfig`: what one NEAT run depends on apart from its seed: the evaluation
  (world, reward, coding and E cycles, those of an :class:`~reproduce.config.ExperimentConfig`),
  the number of generations, and the values of a neat-python config file
  (``reproduce/neat.cfg``).
* :class:`GenomeControllers`: N genomes as the controllers of N robots, through the coding of
  the growing network (``ControllerConfig.encoder()`` / ``.decoder()``): six sonar ranges →
  the 12 input currents of Sect. 6 → the genome's network → 4 outputs, each activation clipped
  to [0, 1] and read as that output neuron's firing rate → the difference decoder's rate EMA →
  two wheel commands. :class:`GenomeController` is one of them as a runner ``Controller``.
* :class:`PopulationEvaluator`: neat-python's fitness function. A generation's genomes drive
  one robot each of one kinematic :class:`sim.PeoplebotWanderVectorEnv` for E cycles; a
  genome's fitness is its robot's reward (run3 by default) summed over those cycles. Every
  robot starts from the world's start pose with the env seeded by the run's seed, so a
  genome's fitness is a function of the genome alone.
* Reporters (neat-python's ``BaseReporter`` hooks: logging and checkpoints stay out of the
  algorithm): :class:`GenerationLog` (one JSON row per generation, the best genome in it),
  :class:`ProgressLine`, :class:`HashedCheckpointer`.
* :func:`run_seed`, :func:`run_seeds`: one seed's evolution, resumable; many seeds on a
  process pool, each stored under ``OUT/neat/<config hash>_<seed>/``.

**Checkpoints are neat-python's own** (``neat.Checkpointer``): gzipped *pickles*, and
unpickling a file runs whatever code it names. So a checkpoint is only ever loaded from its
run's own folder under OUT, and only when its SHA-256 matches the one written beside it after
it was saved (which catches truncated files, not a forger: anyone who can write into OUT can
run code through it). Never copy a checkpoint in from elsewhere; never point OUT at a folder
others can write. Results (``generations.jsonl``, ``best_genome.json``, ``result.json``) are
plain JSON; a finished run's checkpoints are removed.

What a resumed run reproduces (tests/test_evolution.py): neat-python 2.0 pickles Python's
``random`` state with the population, so a run resumed from its checkpoint evaluates the same
genomes with the same fitness, generation by generation, as one that never stopped. The ids
of hidden nodes can differ by a constant: neat-python's config draws one id from its node
counter each time it is pickled, and a restored run counts on from the saved value. Node ids
only name nodes (structure, weights and behaviour are the same), which is why
``best_genome.json`` is compared up to a renumbering of hidden nodes.
"""

from __future__ import annotations

import configparser
import contextlib
import hashlib
import io
import json
import multiprocessing as mp
import os
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import neat
import numpy as np
from neat.reporting import BaseReporter

from growsnn_torch import ControllerConfig
from sim import PeoplebotWanderVectorEnv

from . import cli, experiment
from .config import ConfigError, ExperimentConfig, canonical_json
from .curves import Curve, band
from .executors import default_workers, init_worker, raise_on_sigterm, stop_pool
from .gitinfo import git_commit
from .runner import seed_everything
from .store import write_json, write_text
from .tracking import NestedRun

#: The NEAT config file the scripts use unless ``--neat-config`` names another.
NEAT_CONFIG = Path(__file__).with_name("neat.cfg")
#: Control cycles of one genome's evaluation (E) unless ``--evaluation-cycles`` says otherwise
#: (docs/reproduce.md, "NEAT against growth": why 1000).
EVALUATION_CYCLES = 1000
#: Generations per NEAT run unless ``--generations`` says otherwise.
GENERATIONS = 50
#: Where the NEAT runs are stored under OUT.
NEAT_DIR = "neat"
FORMAT = "growsnn-neat-run"
FORMAT_VERSION = 1
GENERATIONS_FILE = "generations.jsonl"
BEST_GENOME_FILE = "best_genome.json"
RESULT_FILE = "result.json"
CHECKPOINT_PREFIX = "checkpoint-"
#: The sections of a neat-python config file for its default classes, in file order.
NEAT_SECTIONS = (
    "NEAT",
    "DefaultGenome",
    "DefaultSpeciesSet",
    "DefaultStagnation",
    "DefaultReproduction",
)


# ---------------------------------------------------------------------- configuration
def read_neat_file(path: str | os.PathLike[str]) -> dict[str, dict[str, str]]:
    """The values of a neat-python config file, section → key → text (comments dropped), as
    they are hashed and logged. Raises :class:`ConfigError` (one line) for a missing or
    malformed file; the values are checked by :class:`EvolutionConfig`."""
    path = Path(path)
    parser = configparser.ConfigParser()
    try:
        with path.open(encoding="utf-8") as fh:
            parser.read_file(fh)
    except (OSError, UnicodeDecodeError, configparser.Error) as exc:
        raise ConfigError(f"NEAT config {str(path)!r}: {_one_line(exc)}") from None
    extra = [s for s in parser.sections() if s not in NEAT_SECTIONS]
    missing = [s for s in NEAT_SECTIONS if s not in parser.sections()]
    if extra or missing:
        what = f"unknown section [{extra[0]}]" if extra else f"no section [{missing[0]}]"
        raise ConfigError(
            f"NEAT config {str(path)!r}: {what}; expected the sections {list(NEAT_SECTIONS)}"
        )
    return {s: dict(parser.items(s)) for s in NEAT_SECTIONS}


def neat_text(values: Mapping[str, Mapping[str, str]]) -> str:
    """``values`` written back in neat-python's file format."""
    lines = []
    for section in NEAT_SECTIONS:
        lines.append(f"[{section}]")
        lines += [f"{k} = {v}" for k, v in values[section].items()]
        lines.append("")
    return "\n".join(lines)


def neat_config(values: Mapping[str, Mapping[str, str]]) -> neat.Config:
    """neat-python's ``Config`` of ``values`` (its default genome, reproduction, species set
    and stagnation), exactly what is hashed and logged; neat-python's own complaints about a
    value become one-line :class:`ConfigError` s."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "neat.cfg"
        path.write_text(neat_text(values), encoding="utf-8")
        try:
            return neat.Config(
                neat.DefaultGenome,
                neat.DefaultReproduction,
                neat.DefaultSpeciesSet,
                neat.DefaultStagnation,
                str(path),
            )
        except Exception as exc:  # neat raises bare Exception, RuntimeError, NameError, ...
            raise ConfigError(f"NEAT config: {_one_line(exc)}") from None


@dataclass(frozen=True)
class EvolutionConfig:
    """Everything one NEAT run depends on apart from its seed."""

    evaluation: ExperimentConfig
    """The world, reward and coding every genome is evaluated with, and E = its ``cycles``;
    only its ``env``, ``coding`` and ``network.output_pairs`` count (a genome is no growing
    network)."""
    generations: int = GENERATIONS
    neat: Mapping[str, Mapping[str, str]] = field(
        default_factory=lambda: read_neat_file(NEAT_CONFIG)
    )
    """The NEAT config file's values (:func:`read_neat_file`)."""

    def __post_init__(self) -> None:
        if isinstance(self.generations, bool) or not (
            isinstance(self.generations, int) and self.generations >= 1
        ):
            raise ConfigError(f"generations={self.generations!r}: expected an integer >= 1")
        if self.evaluation.env.physics != "kinematic":
            raise ConfigError(
                f"physics={self.evaluation.env.physics!r}: the NEAT population is evaluated in "
                "one kinematic vector env; expected 'kinematic'"
            )
        values = {s: dict(self.neat[s]) for s in NEAT_SECTIONS}
        object.__setattr__(self, "neat", values)
        config = neat_config(values)
        g = config.genome_config
        inputs = 2 * self.evaluation.coding.num_sensors
        outputs = self.num_outputs
        if (g.num_inputs, g.num_outputs) != (inputs, outputs):
            raise ConfigError(
                f"NEAT config: num_inputs = {g.num_inputs}, num_outputs = {g.num_outputs}; "
                f"expected {inputs} and {outputs} (two coded inputs per sonar, two outputs "
                "per wheel)"
            )
        if config.seed is not None:
            raise ConfigError(
                f"NEAT config: seed = {config.seed} in [NEAT]; expected none (runs are seeded "
                "by --seed; a seed in the file would also re-seed a resumed run)"
            )
        if not config.no_fitness_termination:
            raise ConfigError(
                "NEAT config: no_fitness_termination = False; expected True (a run evolves "
                "for --generations generations)"
            )
        if config.pop_size < 2:
            raise ConfigError(f"NEAT config: pop_size = {config.pop_size}; expected >= 2")

    @property
    def evaluation_cycles(self) -> int:
        """E: control cycles of one genome's evaluation."""
        return self.evaluation.cycles

    @property
    def population_size(self) -> int:
        return int(self.neat["NEAT"]["pop_size"])

    @property
    def output_pairs(self) -> tuple[tuple[int, int], ...]:
        return tuple(self.evaluation.network.output_pairs)

    @property
    def num_outputs(self) -> int:
        return 1 + max(max(p) for p in self.output_pairs)

    def to_dict(self) -> dict[str, Any]:
        """The stored form: E, generations and population size first, then the evaluation's
        world, reward, env keys and coding (as in an ExperimentConfig's stored form), the
        output pairs and the NEAT file's values."""
        full = self.evaluation.to_dict()
        skip = ("cycles", "controller", "network", "record_every")
        return {
            "evaluation_cycles": self.evaluation_cycles,
            "generations": self.generations,
            "population_size": self.population_size,
            **{k: v for k, v in full.items() if k not in skip},
            "output_pairs": full["network"]["output_pairs"],
            "neat": {s: dict(v) for s, v in self.neat.items()},
        }

    def config_hash(self) -> str:
        """SHA-256 (hex) of the canonical JSON of :meth:`to_dict`."""
        return hashlib.sha256(canonical_json(self.to_dict()).encode()).hexdigest()

    def neat_config(self) -> neat.Config:
        return neat_config(self.neat)


# ---------------------------------------------------------------------- genomes as controllers
def phenotype(genome: Any, config: neat.Config) -> Any:
    """The network of ``genome``: neat-python's ``FeedForwardNetwork`` (``feed_forward =
    True``) or ``RecurrentNetwork``."""
    if config.genome_config.feed_forward:
        return neat.nn.FeedForwardNetwork.create(genome, config)
    return neat.nn.RecurrentNetwork.create(genome, config)


class GenomeControllers:
    """N genome networks as the controllers of N robots (see the module doc), one
    :meth:`step` per control cycle for all of them. ``currents`` ``[N, 12]``, ``outputs``
    ``[N, 4]`` (the rates fed to the decoder) and ``rates`` (the decoder's EMA) are kept:
    the last cycle's, for inspection."""

    def __init__(
        self,
        networks: Sequence[Any],
        coding: ControllerConfig,
        output_pairs: tuple[tuple[int, int], ...],
    ) -> None:
        self.networks = list(networks)
        self.encoder = coding.encoder()
        self.decoder = coding.decoder(output_pairs)
        n = len(self.networks)
        self.currents = np.zeros((n, self.encoder.num_inputs), np.float32)
        self.outputs = np.zeros((n, 1 + max(max(p) for p in output_pairs)), np.float32)
        self.rates = np.zeros_like(self.outputs)

    def step(self, observations: np.ndarray) -> np.ndarray:
        """Sonar ranges ``[N, sonars]`` → wheel commands ``[N, 2]``: the encoder's float32
        currents (bit-identical to the growing network's), each network's outputs clipped to
        [0, 1], the decoder's rate EMA and difference (``decode_rates``)."""
        self.encoder.encode_array(np.asarray(observations, np.float32), self.currents)
        for i, net in enumerate(self.networks):
            self.outputs[i] = net.activate(self.currents[i].tolist())
        np.clip(self.outputs, 0.0, 1.0, out=self.outputs)
        return self.decoder.decode_rates(self.outputs, self.rates)


class GenomeController:
    """One genome's network as a runner ``Controller`` (``step(observation, reward)``; the
    reward is not an input of an evolved network): the frozen tests drive it with
    :func:`reproduce.runner.run_cycles`, as the grown networks are driven."""

    network = None
    """No growing network."""

    def __init__(
        self,
        network: Any,
        coding: ControllerConfig,
        output_pairs: tuple[tuple[int, int], ...],
    ) -> None:
        self.controllers = GenomeControllers([network], coding, output_pairs)

    def step(self, observation: np.ndarray, reward: float) -> np.ndarray:
        return self.controllers.step(np.asarray(observation)[None, :])[0].copy()


def genome_to_dict(genome: Any) -> dict[str, Any]:
    """A ``DefaultGenome`` as plain data: its key, fitness, nodes and connections, each gene
    with its attributes, in the genome's own (insertion) order, which sets the order of the
    sums in its network and so its exact outputs."""
    return {
        "key": genome.key,
        "fitness": genome.fitness,
        "nodes": [
            {
                "key": k,
                "bias": n.bias,
                "response": n.response,
                "activation": n.activation,
                "aggregation": n.aggregation,
                "time_constant": n.time_constant,
            }
            for k, n in genome.nodes.items()
        ],
        "connections": [
            {
                "in": i,
                "out": o,
                "weight": c.weight,
                "enabled": c.enabled,
                "innovation": c.innovation,
            }
            for (i, o), c in genome.connections.items()
        ],
    }


def genome_from_dict(data: Mapping[str, Any], config: neat.Config) -> Any:
    """The ``DefaultGenome`` that :func:`genome_to_dict` wrote (its network computes the same
    outputs bit for bit)."""
    g = config.genome_config
    genome = neat.DefaultGenome(int(data["key"]))
    for n in data["nodes"]:
        node = g.node_gene_type(int(n["key"]))
        for name in ("bias", "response", "activation", "aggregation", "time_constant"):
            setattr(node, name, n[name])
        genome.nodes[node.key] = node
    for c in data["connections"]:
        key = (int(c["in"]), int(c["out"]))
        conn = g.connection_gene_type(key, innovation=int(c["innovation"]))
        conn.weight, conn.enabled = float(c["weight"]), bool(c["enabled"])
        genome.connections[key] = conn
    genome.fitness = data.get("fitness")
    return genome


def genome_controller(data: Mapping[str, Any], evolution: EvolutionConfig) -> GenomeController:
    """The controller of a stored genome (:func:`genome_to_dict`) under ``evolution``."""
    config = evolution.neat_config()
    network = phenotype(genome_from_dict(data, config), config)
    ev = evolution.evaluation
    return GenomeController(network, ev.coding, evolution.output_pairs)


# ---------------------------------------------------------------------- evaluation
@dataclass(frozen=True)
class Score:
    """One genome's evaluation."""

    fitness: float
    """Reward summed over the E cycles."""
    crashes: int
    distance_m: float


def drive(
    controllers: GenomeControllers, env: PeoplebotWanderVectorEnv, cycles: int, seed: int
) -> list[Score]:
    """Robot i driven by genome i for ``cycles`` cycles from ``reset`` (every robot seeded
    with ``seed``): its summed reward, crashes and path length."""
    n = env.num_envs
    obs, _ = env.reset(seed=[seed] * n)
    total = np.zeros(n)
    crashes = np.zeros(n, np.int64)
    distance = np.zeros(n)
    for _ in range(cycles):
        obs, reward, _, _, info = env.step(controllers.step(obs))
        total += reward
        crashes += info["crash"]
        distance = info["distance_m"]
    rows = zip(total, crashes, distance, strict=True)
    return [Score(float(t), int(c), float(d)) for t, c, d in rows]


class PopulationEvaluator:
    """neat-python's fitness function (``population.run(evaluator, n)``): all genomes of a
    generation in one vector env, E cycles; sets each genome's fitness, keeps its
    :class:`Score` in :attr:`scores` (by genome key) for the reporters."""

    def __init__(self, evolution: EvolutionConfig, seed: int) -> None:
        self.evolution = evolution
        self.seed = seed
        self.scores: dict[int, Score] = {}
        self._env: PeoplebotWanderVectorEnv | None = None

    def _env_of(self, n: int) -> PeoplebotWanderVectorEnv:
        if self._env is None or self._env.num_envs != n:
            self.close()
            self._env = PeoplebotWanderVectorEnv.of(self.evolution.evaluation.env, n)
        return self._env

    def __call__(self, genomes: list[tuple[int, Any]], config: neat.Config) -> None:
        ev = self.evolution.evaluation
        networks = [phenotype(g, config) for _, g in genomes]
        controllers = GenomeControllers(networks, ev.coding, self.evolution.output_pairs)
        scores = drive(controllers, self._env_of(len(genomes)), ev.cycles, self.seed)
        self.scores = {}
        for (key, genome), score in zip(genomes, scores, strict=True):
            genome.fitness = score.fitness
            self.scores[key] = score

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None


# ---------------------------------------------------------------------- reporters
class GenerationLog(BaseReporter):
    """One row per evaluated generation (appended to ``path`` as a JSON line and kept in
    :attr:`rows`): the robot-cycles spent so far, the best genome's fitness, mean reward per
    cycle, crashes and path, the population's mean fitness, species, the best genome's size,
    the wall time so far, and the best genome itself."""

    def __init__(
        self,
        path: Path,
        evaluator: PopulationEvaluator,
        rows: list[dict[str, Any]] | None = None,
    ) -> None:
        self.path = path
        self.evaluator = evaluator
        self.rows = list(rows or [])
        self._generation = 0
        self._t0 = time.perf_counter()

    def start_generation(self, generation: int) -> None:
        self._generation = generation
        self._t0 = time.perf_counter()

    def post_evaluate(self, config: Any, population: Any, species: Any, best_genome: Any) -> None:
        e = self.evaluator.evolution.evaluation_cycles
        before = self.rows[-1] if self.rows else {"robot_cycles": 0, "wall_s": 0.0}
        score = self.evaluator.scores[best_genome.key]
        fitness = [g.fitness for g in population.values()]
        row = {
            "generation": self._generation,
            "robot_cycles": before["robot_cycles"] + len(population) * e,
            "genomes": len(population),
            "best_fitness": score.fitness,
            "best_reward": score.fitness / e,
            "best_crashes": score.crashes,
            "best_distance_m": score.distance_m,
            "mean_fitness": float(np.mean(fitness)),
            "mean_reward": float(np.mean(fitness)) / e,
            "species": len(species.species),
            "best_hidden_nodes": sum(
                k not in config.genome_config.output_keys for k in best_genome.nodes
            ),  # fmt: skip
            "best_connections": sum(c.enabled for c in best_genome.connections.values()),
            "wall_s": before["wall_s"] + time.perf_counter() - self._t0,
            "best_genome": genome_to_dict(best_genome),
        }
        self.rows.append(row)
        with self.path.open("a", encoding="utf-8") as fh:
            fh.write(json.dumps(row, allow_nan=False) + "\n")
            fh.flush()
            os.fsync(fh.fileno())


class ProgressLine(BaseReporter):
    """One line on stderr per generation (the latest row of a :class:`GenerationLog`)."""

    def __init__(self, seed: int, log: GenerationLog, generations: int) -> None:
        self.seed, self.log, self.generations = seed, log, generations

    def post_evaluate(self, config: Any, population: Any, species: Any, best_genome: Any) -> None:
        r = self.log.rows[-1]
        print(
            f"neat seed {self.seed}: generation {r['generation'] + 1}/{self.generations}, "
            f"best reward {r['best_reward']:.3f}/cycle, {r['best_crashes']} crashes, "
            f"{r['species']} species, {r['robot_cycles']:.3g} robot-cycles, {r['wall_s']:.0f} s",
            file=sys.stderr,
            flush=True,
        )


class HashedCheckpointer(neat.Checkpointer):
    """neat-python's ``Checkpointer`` at every generation into ``folder``, quiet (it prints
    a line per file on stdout), with the file's SHA-256 written beside it once it is complete
    (``checkpoint-<g>.sha256``; :func:`latest_checkpoint` loads nothing else); all but the two
    newest checkpoints are removed."""

    def __init__(self, folder: Path) -> None:
        super().__init__(1, None, str(folder / CHECKPOINT_PREFIX))
        self.folder = folder

    def save_checkpoint(self, config: Any, population: Any, species_set: Any, generation: int):
        with contextlib.redirect_stdout(io.StringIO()):
            super().save_checkpoint(config, population, species_set, generation)
        path = self.folder / f"{CHECKPOINT_PREFIX}{generation}"
        write_text(_digest_path(path), _sha256(path) + "\n")
        for old, g in _checkpoints(self.folder):
            if g < generation - 1:
                old.unlink(missing_ok=True)
                _digest_path(old).unlink(missing_ok=True)


def _digest_path(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _checkpoints(folder: Path) -> list[tuple[Path, int]]:
    """The checkpoint files in ``folder`` (complete or not), by generation."""
    out = []
    for path in folder.glob(f"{CHECKPOINT_PREFIX}*"):
        suffix = path.name[len(CHECKPOINT_PREFIX) :]
        if suffix.isdigit():
            out.append((path, int(suffix)))
    return sorted(out, key=lambda pg: pg[1])


def latest_checkpoint(folder: Path) -> tuple[Path, int] | None:
    """The newest checkpoint in ``folder`` whose SHA-256 matches its ``.sha256``, and the
    generation it continues with; None if there is none. A checkpoint without a matching
    digest (cut short, or not written by this code) is reported on stderr and skipped."""
    for path, generation in reversed(_checkpoints(folder)):
        digest = _digest_path(path)
        if digest.is_file() and digest.read_text(encoding="utf-8").strip() == _sha256(path):
            return path, generation
        print(f"{path}: no matching {digest.name}; not loaded", file=sys.stderr)
    return None


# ---------------------------------------------------------------------- one seed
@dataclass
class EvolutionRun:
    """A finished NEAT run as stored: its rows (one per generation) and its best genome."""

    seed: int
    folder: Path
    rows: list[dict[str, Any]]
    best: dict[str, Any]
    """The row of the best genome of the run (the earliest generation with the highest
    fitness); its genome is ``best["best_genome"]``."""
    doc: dict[str, Any]
    """``result.json``."""

    @property
    def robot_cycles(self) -> int:
        return int(self.rows[-1]["robot_cycles"])


def run_folder(out: str | os.PathLike[str], evolution: EvolutionConfig, seed: int) -> Path:
    """Where the NEAT run (evolution, seed) is stored: ``OUT/neat/<config hash>_<seed>``."""
    return Path(out) / NEAT_DIR / f"{evolution.config_hash()}_{seed}"


def is_finished(folder: Path, evolution: EvolutionConfig, seed: int) -> bool:
    """Whether ``folder`` holds the finished run (evolution, seed)."""
    try:
        doc = json.loads((folder / RESULT_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return (
        doc.get("format") == FORMAT
        and doc.get("config_hash") == evolution.config_hash()
        and doc.get("seed") == seed
        and doc.get("generations") == evolution.generations
    )


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a generations file (a last line cut short by a kill is dropped)."""
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:
            break
    return rows


def best_row(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The row of the run's best genome: highest fitness, the earliest generation of it."""
    return max(rows, key=lambda r: (r["best_fitness"], -r["generation"]))


def run_seed(
    evolution: EvolutionConfig,
    seed: int,
    folder: str | os.PathLike[str],
    *,
    resume: bool = False,
    progress: bool = False,
    generations: int | None = None,
) -> Path:
    """Evolve ``evolution.generations`` generations with ``seed`` into ``folder``; returns
    the path of its ``result.json`` (written last). A finished run there is kept as it is.

    With ``resume``, an unfinished run continues from its newest intact checkpoint (see the
    module doc); without, it starts again. ``generations`` stops after that many generations
    in all without writing the result (a run cut short, for tests); the next call resumes."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    result = folder / RESULT_FILE
    if is_finished(folder, evolution, seed):
        return result
    seed_everything(seed)  # the fixed seeding block; neat draws from Python's `random`
    found = latest_checkpoint(folder) if resume else None
    log_path = folder / GENERATIONS_FILE
    if found is None:
        for path in [*folder.glob(f"{CHECKPOINT_PREFIX}*"), log_path, result]:
            path.unlink(missing_ok=True)  # an unfinished run's leftovers: it starts again
        population = neat.Population(evolution.neat_config(), seed=seed)
        rows: list[dict[str, Any]] = []
    else:
        path, generation = found
        population = neat.Checkpointer.restore_checkpoint(str(path))
        rows = [r for r in read_rows(log_path) if r["generation"] < generation]
        write_text(log_path, "".join(json.dumps(r, allow_nan=False) + "\n" for r in rows))
    evaluator = PopulationEvaluator(evolution, seed)
    log = GenerationLog(log_path, evaluator, rows)
    population.add_reporter(log)
    if progress:
        population.add_reporter(ProgressLine(seed, log, evolution.generations))
    population.add_reporter(HashedCheckpointer(folder))
    stop = evolution.generations if generations is None else min(generations, evolution.generations)
    try:
        if stop > population.generation:
            population.run(evaluator, stop - population.generation)
    finally:
        evaluator.close()
    if len(log.rows) < evolution.generations:
        return result
    best = best_row(log.rows)
    write_json(folder / BEST_GENOME_FILE, {"generation": best["generation"], **best["best_genome"]})
    final = log.rows[-1]
    doc = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "config_hash": evolution.config_hash(),
        "seed": seed,
        "generations": len(log.rows),
        "robot_cycles": final["robot_cycles"],
        "best": {k: v for k, v in best.items() if k != "best_genome"},
        "final": {k: v for k, v in final.items() if k != "best_genome"},
        "wall_s": final["wall_s"],
        "neat_python": neat.__version__,
        "git_commit": git_commit(),
        "files": {"generations": GENERATIONS_FILE, "best_genome": BEST_GENOME_FILE},
        "config": evolution.to_dict(),
    }
    write_json(result, doc)
    for path, _ in _checkpoints(folder):  # finished: the result supersedes them
        path.unlink(missing_ok=True)
        _digest_path(path).unlink(missing_ok=True)
    return result


def load_run(folder: Path) -> EvolutionRun:
    """A finished run as :func:`run_seed` stored it."""
    doc = json.loads((folder / RESULT_FILE).read_text(encoding="utf-8"))
    rows = read_rows(folder / GENERATIONS_FILE)[: doc["generations"]]
    return EvolutionRun(int(doc["seed"]), folder, rows, best_row(rows), doc)


# ---------------------------------------------------------------------- many seeds
@dataclass
class Evolutions:
    """What :func:`run_seeds` did: the runs in seed order, how many ran and were reused."""

    runs: list[EvolutionRun]
    ran: int
    reused: int


def _run_seed_task(evolution: EvolutionConfig, seed: int, folder: str, resume: bool,
                   progress: bool) -> int:  # fmt: skip
    run_seed(evolution, seed, folder, resume=resume, progress=progress)
    return seed


def run_seeds(
    evolution: EvolutionConfig,
    seeds: Sequence[int],
    out: str | os.PathLike[str],
    workers: int | None = None,
    *,
    resume: bool = False,
    progress: bool = False,
    on_result: Callable[[EvolutionRun], None] | None = None,
) -> Evolutions:
    """Every seed's run of ``evolution`` not already stored under ``OUT/neat``, on a spawn
    process pool of ``workers`` (default: all cores; 1: in this process), one seed per task;
    a run's population is evaluated in its worker's one vector env. ``on_result(run)`` gets
    each run as soon as it is stored, then the reused ones in seed order (as
    :func:`reproduce.parallel.run_many` does). Results do not depend on ``workers``.

    SIGTERM (``SystemExit(143)`` in the main thread), Ctrl-C or a failure stops the runs,
    the workers' by SIGTERM: each keeps its newest checkpoint for ``resume``."""
    folders = {s: run_folder(out, evolution, s) for s in seeds}
    todo = [s for s in seeds if not is_finished(folders[s], evolution, s)]
    delivered: set[int] = set()

    def stored(seed: int) -> None:
        if on_result is not None:
            on_result(load_run(folders[seed]))
        delivered.add(seed)

    workers = max(1, min(workers or default_workers(), len(todo) or 1))
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, raise_on_sigterm) if main else None
    try:
        if workers == 1:
            for s in todo:
                run_seed(evolution, s, folders[s], resume=resume, progress=progress)
                stored(s)
        else:
            _run_pool(evolution, todo, folders, workers, resume, progress, stored)
    finally:
        if main:
            signal.signal(signal.SIGTERM, previous)
    for s in seeds:
        if s not in delivered:
            stored(s)
    return Evolutions([load_run(folders[s]) for s in seeds], len(todo), len(seeds) - len(todo))


def _run_pool(
    evolution: EvolutionConfig,
    todo: Sequence[int],
    folders: Mapping[int, Path],
    workers: int,
    resume: bool,
    progress: bool,
    stored: Callable[[int], None],
) -> None:
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(
        workers, ctx, initializer=init_worker, initargs=(os.getpid(),)
    ) as pool:
        futures = {
            pool.submit(_run_seed_task, evolution, s, str(folders[s]), resume, progress)
            for s in todo
        }
        try:
            while futures:
                done, futures = wait(futures, return_when=FIRST_COMPLETED)
                for f in done:
                    stored(f.result())
        except BaseException:
            stop_pool(pool, futures)  # a worker's newest checkpoint stays for --resume
            raise


# ---------------------------------------------------------------------- the scripts' parts
@dataclass(frozen=True)
class NeatArgs:
    """The NEAT flags of neat_baseline.py and neat_vs_growth.py."""

    seeds: int = cli.flag(10, "seeds: runs use seed..seed+seeds-1", cli.positive_int)
    evaluation_cycles: int = cli.flag(
        EVALUATION_CYCLES,
        "control cycles of one genome's evaluation (E); its fitness is its reward summed over them",
        cli.positive_int,
    )
    generations: int = cli.flag(GENERATIONS, "generations per NEAT run", cli.positive_int)
    population: int | None = cli.flag(
        None,
        "genomes per generation (default: pop_size of the NEAT config file, 50)",
        cli.bounded_int(2),
    )
    neat_config: Path = cli.flag(
        NEAT_CONFIG,
        "neat-python config file (population size, mutation rates, species, ...; default "
        "reproduce/neat.cfg)",
        Path,
        metavar="PATH",
    )


def evolution_of(
    parser: cli.Parser, args: NeatArgs, evaluation: ExperimentConfig
) -> EvolutionConfig:
    """The NEAT runs' configuration from the flags, each genome evaluated as ``evaluation``
    with ``--evaluation-cycles`` cycles; exits 2 with one line on a bad file or value."""
    if evaluation.env.physics != "kinematic":
        parser.fail(
            f"physics={evaluation.env.physics!r}: NEAT evaluates a generation in one kinematic "
            "vector env, and what it is compared with runs in the same physics; expected "
            "'kinematic'"
        )
    try:
        values = read_neat_file(args.neat_config)
        if args.population is not None:
            values["NEAT"]["pop_size"] = str(args.population)
        return EvolutionConfig(
            evaluation.replace(cycles=args.evaluation_cycles), args.generations, values
        )
    except ConfigError as exc:
        parser.fail(f"--neat-config {str(args.neat_config)!r}: {exc}")


def neat_runs(
    evolution: EvolutionConfig,
    seeds: Sequence[int],
    out: Path,
    workers: int | None,
    resume: bool,
    progress: bool,
    source: str,
    done: Callable[[Evolutions], None],
) -> experiment.OtherRuns:
    """The NEAT seeds as the other runs of a script's plan: run (or reused) after its sweep,
    each logged as the nested run ``<source> neat seed<s>`` when stored; ``done`` gets them
    all."""

    def run(log: Callable[[NestedRun], None]) -> None:
        def stored(r: EvolutionRun) -> None:
            log(nested_run(r, evolution, f"{source} neat seed{r.seed}"))

        done(run_seeds(evolution, seeds, out, workers, resume=resume, progress=progress,
                       on_result=stored))  # fmt: skip

    p, e, g = evolution.population_size, evolution.evaluation_cycles, evolution.generations
    return experiment.OtherRuns(
        label="NEAT",
        what=f"{g} generations x {p} genomes x {e} cycles ({p * e * g:.3g} robot-cycles each)",
        config=evolution,
        seeds=list(seeds),
        where=Path(out) / NEAT_DIR,
        stored=lambda: sum(is_finished(run_folder(out, evolution, s), evolution, s) for s in seeds),
        run=run,
    )


def neat_curves(runs: Sequence[EvolutionRun]) -> dict[str, Curve]:
    """Per generation, over seeds: the best genome's mean reward per cycle (``reward``) and
    its crashes per 1000 cycles (``crashes``), against the robot-cycles spent by the end of
    that generation's evaluation (the seeds' mean; equal when every generation has
    ``pop_size`` genomes)."""
    n = min(len(r.rows) for r in runs)
    x = np.mean([[row["robot_cycles"] for row in r.rows[:n]] for r in runs], axis=0)
    e = runs[0].doc["config"]["evaluation_cycles"]
    reward = [np.array([row["best_reward"] for row in r.rows[:n]]) for r in runs]
    crashes = [np.array([1000.0 * row["best_crashes"] / e for row in r.rows[:n]]) for r in runs]
    return {"reward": band(x, reward), "crashes": band(x, crashes)}


def first_reaching(x: np.ndarray, y: np.ndarray, level: float) -> int | None:
    """The first ``x`` at which ``y`` is at least ``level`` (None: never)."""
    hit = np.flatnonzero(np.asarray(y) >= level)
    return int(x[hit[0]]) if hit.size else None


# ---------------------------------------------------------------------- tracking
def nested_run(run: EvolutionRun, evolution: EvolutionConfig, name: str) -> NestedRun:
    """One seed's run as an MLflow nested run: metrics per generation (step = generation:
    the best genome's reward per cycle, fitness, crashes and path, the mean fitness, species,
    the best genome's size, robot-cycles and wall time so far), the best genome and the
    generations file as artifacts."""
    keys = (
        "best_reward",
        "best_fitness",
        "best_crashes",
        "best_distance_m",
        "mean_reward",
        "species",
        "best_hidden_nodes",
        "best_connections",
        "robot_cycles",
        "wall_s",
    )
    points = [(k, float(r[k]), int(r["generation"])) for r in run.rows for k in keys]
    last = int(run.rows[-1]["generation"])
    points += [(f"run_best.{k}", float(run.best[k]), last) for k in keys[:4]]
    return NestedRun(
        name=name,
        config=evolution,
        seed=run.seed,
        tags={"controller": "neat", "variant": "neat"},
        metrics=points,
        artifacts=[run.folder / BEST_GENOME_FILE, run.folder / GENERATIONS_FILE],
    )


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


__all__ = [
    "BEST_GENOME_FILE",
    "EVALUATION_CYCLES",
    "GENERATIONS",
    "GENERATIONS_FILE",
    "NEAT_CONFIG",
    "EvolutionConfig",
    "EvolutionRun",
    "Evolutions",
    "GenerationLog",
    "GenomeController",
    "GenomeControllers",
    "HashedCheckpointer",
    "NeatArgs",
    "PopulationEvaluator",
    "ProgressLine",
    "Score",
    "best_row",
    "drive",
    "evolution_of",
    "first_reaching",
    "genome_controller",
    "genome_from_dict",
    "genome_to_dict",
    "is_finished",
    "latest_checkpoint",
    "load_run",
    "neat_config",
    "neat_curves",
    "neat_runs",
    "neat_text",
    "nested_run",
    "phenotype",
    "read_neat_file",
    "read_rows",
    "run_folder",
    "run_seed",
    "run_seeds",
]
