"""reproduce.evolution: NEAT genomes coded like the growing network, a fitness that is the env's
summed reward, one seed one result, and what a resume from neat-python's checkpoint keeps."""

from __future__ import annotations

import gzip
import json
import pickle
import random
from pathlib import Path

import neat
import numpy as np
import pytest
import torch

from growsnn_torch import ControllerConfig
from reproduce import evolution as evo
from reproduce.config import ConfigError, ExperimentConfig
from reproduce.resume import LoopState
from reproduce.runner import RunRecords, run_cycles
from sim import PeoplebotWanderEnv

E = 60  # cycles per evaluation: enough for the robots to part ways


def evaluation(cycles: int = E, **env: object) -> ExperimentConfig:
    return ExperimentConfig.from_dict({"cycles": cycles, "physics": "kinematic", **env})


def evolution(generations: int = 3, pop: int = 6, **neat_values: str) -> evo.EvolutionConfig:
    values = evo.read_neat_file(evo.NEAT_CONFIG)
    values["NEAT"]["pop_size"] = str(pop)
    for key, value in neat_values.items():
        section = "NEAT" if key in values["NEAT"] or key == "seed" else "DefaultGenome"
        values[section][key] = value
    return evo.EvolutionConfig(evaluation(), generations, values)


def one_connection_genome(config: neat.Config, weight: float) -> object:
    """Four output nodes of bias 0, one connection: input 0 (sonar 0's "far" neuron) to
    output 0 (the left wheel's forward neuron)."""
    nodes = [
        {"key": k, "bias": 0.0, "response": 1.0, "activation": "sigmoid",
         "aggregation": "sum", "time_constant": 1.0}
        for k in range(4)
    ]  # fmt: skip
    conn = {"in": -1, "out": 0, "weight": weight, "enabled": True, "innovation": 1}
    return evo.genome_from_dict({"key": 1, "nodes": nodes, "connections": [conn]}, config)


def test_genome_controller_maps_the_12_coded_inputs_through_the_growing_networks_decoder():
    ev = evolution()
    config = ev.neat_config()
    genome = one_connection_genome(config, 0.8)
    net = evo.phenotype(genome, config)
    assert (len(net.input_nodes), len(net.output_nodes)) == (12, 4)
    coding = ControllerConfig()
    controllers = evo.GenomeControllers([net], coding, ev.output_pairs)
    encoder, decoder = coding.encoder(), coding.decoder(ev.output_pairs)  # the network's own
    rng = np.random.default_rng(0)
    for _ in range(30):
        sonar = rng.uniform(0.0, 5.0, 6).astype(np.float32)
        action = controllers.step(sonar[None, :])[0]
        currents = encoder.encode(torch.from_numpy(sonar))
        assert np.array_equal(controllers.currents[0], currents.numpy())  # the same bits
        expected_out = 1.0 / (1.0 + np.exp(-5.0 * 0.8 * float(currents[0])))  # neat's sigmoid
        assert controllers.outputs[0, 0] == pytest.approx(expected_out, rel=1e-6)
        # outputs 1..3 have no input: neat's sigmoid of their bias 0
        assert controllers.outputs[0, 1:].tolist() == [0.5, 0.5, 0.5]
        reference = decoder.decode(torch.from_numpy(controllers.outputs[0].copy()))
        np.testing.assert_allclose(action, reference.numpy(), rtol=0, atol=1e-6)
    assert action[0] > action[1] - 1e-6  # only the left forward neuron is driven harder


def test_a_stored_genome_rebuilds_the_same_network():
    ev = evolution()
    config = ev.neat_config()
    population = neat.Population(config, seed=3)
    rng = np.random.default_rng(1)
    for genome in list(population.population.values())[:3]:
        genome.fitness = 1.5
        copy = evo.genome_from_dict(json.loads(json.dumps(evo.genome_to_dict(genome))), config)
        a, b = evo.phenotype(genome, config), evo.phenotype(copy, config)
        for _ in range(5):
            x = rng.uniform(0, 1, 12).tolist()
            assert a.activate(x) == b.activate(x)
        assert copy.fitness == 1.5


def test_fitness_is_the_envs_run3_reward_summed_over_the_e_cycles():
    ev = evolution(pop=5)
    config = ev.neat_config()
    genomes = list(neat.Population(config, seed=0).population.items())
    evaluator = evo.PopulationEvaluator(ev, seed=4)
    try:
        evaluator(genomes, config)
    finally:
        evaluator.close()
    assert ev.evaluation.env.reward == "run3"
    fitness = [g.fitness for _, g in genomes]
    assert len(set(fitness)) > 1  # the genomes drive differently
    for key, genome in genomes:
        controller = evo.GenomeController(
            evo.phenotype(genome, config), ev.evaluation.coding, ev.output_pairs
        )
        env = PeoplebotWanderEnv(ev.evaluation.env)  # one robot alone, the runner's loop
        try:
            obs, _ = env.reset(seed=4)
            records = RunRecords.empty(E)
            run_cycles(env, controller, LoopState(env, controller, 0, obs, 0.0, {}, 0.0),
                       records, 1, E, ())  # fmt: skip
        finally:
            env.close()
        reward = records.cycle["reward"]
        assert len(reward) == E
        assert genome.fitness == sum(reward.tolist())  # summed in cycle order, exactly
        assert evaluator.scores[key].crashes == int(records.cycle["crash"].sum())


def run(ev: evo.EvolutionConfig, seed: int, folder: Path, **kw: object) -> evo.EvolutionRun:
    evo.run_seed(ev, seed, folder, **kw)
    return evo.load_run(folder)


def without_wall_time(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def renumbered(genome: dict) -> dict:
    """The genome with its hidden nodes numbered 4, 5, ... in the order of their ids (and no
    genome key): equal for two genomes that differ only in what their hidden nodes are
    called."""
    hidden = sorted(n["key"] for n in genome["nodes"] if n["key"] >= 4)
    name = {k: 4 + i for i, k in enumerate(hidden)}

    def rename(k: int) -> int:
        return name.get(k, k)

    nodes = [{**n, "key": rename(n["key"])} for n in genome["nodes"]]
    conns = [{**c, "in": rename(c["in"]), "out": rename(c["out"])} for c in genome["connections"]]
    return {"fitness": genome["fitness"], "nodes": nodes, "connections": conns}


def population_at(folder: Path, generation: int) -> dict[int, dict]:
    """The genomes of the checkpoint a run wrote for ``generation`` (our own file)."""
    with gzip.open(folder / f"{evo.CHECKPOINT_PREFIX}{generation}") as fh:
        _, _, population, _, _ = pickle.load(fh)
    return {k: evo.genome_to_dict(g) for k, g in population.items()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """Seed 5 with 8 genomes: 5 generations (of 6) in one go, never stopped: its rows, and
    the population it made for its fifth generation (in its checkpoint)."""
    ev = evolution(generations=6, pop=8, node_add_prob="0.6")  # hidden nodes within 4
    folder = tmp_path_factory.mktemp("neat") / "a"
    evo.run_seed(ev, 5, folder, generations=5)
    return ev, evo.read_rows(folder / evo.GENERATIONS_FILE), population_at(folder, 4)


def test_the_same_seed_gives_the_same_best_genome(reference, tmp_path):
    ev, _, _ = reference
    a, b = run(ev, 5, tmp_path / "a"), run(ev, 5, tmp_path / "b")
    assert without_wall_time(b.rows) == without_wall_time(a.rows)
    assert b.best["best_genome"] == a.best["best_genome"]
    stored = json.loads((tmp_path / "b" / evo.BEST_GENOME_FILE).read_text())
    assert stored == {"generation": a.best["generation"], **a.best["best_genome"]}
    other = run(ev, 6, tmp_path / "c")
    assert other.best["best_genome"] != a.best["best_genome"]
    assert [r["robot_cycles"] for r in a.rows] == [8 * E * (g + 1) for g in range(6)]
    # the fitness is a function of the genome, and the two elites are kept: the best of each
    # generation is at least the one before
    best = [r["best_fitness"] for r in a.rows]
    assert best == sorted(best)


def test_a_resumed_run_evaluates_what_an_uninterrupted_one_does(reference, tmp_path):
    ev, rows, fifth = reference
    folder = tmp_path / "b"
    evo.run_seed(ev, 5, folder, generations=2)  # stopped after two generations
    assert not (folder / evo.RESULT_FILE).exists()
    found = evo.latest_checkpoint(folder)
    assert found is not None and found[1] == 2
    with gzip.open(found[0]) as fh:  # our own file: neat-python keeps Python's random state
        generation, _, _, _, state = pickle.load(fh)
    assert generation == 2
    random.seed(12345)
    neat.Checkpointer.restore_checkpoint(str(found[0]))
    assert random.getstate() == state
    evo.run_seed(ev, 5, folder, resume=True, generations=5)
    resumed = evo.read_rows(folder / evo.GENERATIONS_FILE)
    fields = ("generation", "robot_cycles", "best_fitness", "mean_fitness", "best_crashes",
              "species", "best_hidden_nodes", "best_connections")  # fmt: skip
    assert [[r[f] for f in fields] for r in resumed] == [[r[f] for f in fields] for r in rows]
    for ra, rb in zip(rows, resumed, strict=True):
        assert rb["best_genome"]["key"] == ra["best_genome"]["key"]
        assert renumbered(rb["best_genome"]) == renumbered(ra["best_genome"])
    # the whole population it made for the fifth generation, up to the names of hidden
    # nodes (neat-python's config draws a node id each time it is pickled; a restored run
    # counts on from the saved value)
    made = population_at(folder, 4)
    assert sorted(made) == sorted(fifth)
    assert sum(n["key"] >= 4 for g in fifth.values() for n in g["nodes"]) > 0
    assert {k: renumbered(g) for k, g in made.items()} == {
        k: renumbered(g) for k, g in fifth.items()
    }
    finished = run(ev, 5, folder, resume=True)
    assert len(finished.rows) == 6
    assert not evo._checkpoints(folder)  # a finished run keeps no pickle


def test_a_checkpoint_without_its_digest_is_not_loaded(reference, tmp_path, capsys):
    ev, _, _ = reference
    folder = tmp_path / "b"
    evo.run_seed(ev, 5, folder, generations=3)
    newest, generation = evo.latest_checkpoint(folder)
    assert generation == 3
    newest.write_bytes(newest.read_bytes()[:100])  # cut short after its digest was written
    assert evo.latest_checkpoint(folder) == (folder / f"{evo.CHECKPOINT_PREFIX}2", 2)
    assert f"{newest}: no matching" in capsys.readouterr().err
    (folder / f"{evo.CHECKPOINT_PREFIX}2.sha256").unlink()
    assert evo.latest_checkpoint(folder) is None
    assert [g for _, g in evo._checkpoints(folder)] == [2, 3]  # the two newest are kept


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"num_inputs": "10"}, "num_inputs = 10, num_outputs = 4; expected 12 and 4"),
        ({"seed": "3"}, "seed = 3 in [NEAT]; expected none"),
        ({"no_fitness_termination": "False"}, "no_fitness_termination = False; expected True"),
        ({"feed_forward": "maybe"}, "NEAT config:"),
    ],
)
def test_a_neat_config_that_does_not_fit_is_refused_in_one_line(change, message):
    with pytest.raises(ConfigError) as info:
        evolution(**change)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_the_evaluation_must_be_kinematic_and_the_file_complete(tmp_path):
    values = evo.read_neat_file(evo.NEAT_CONFIG)
    dynamic = ExperimentConfig.from_dict({"cycles": E})
    with pytest.raises(ConfigError, match="expected 'kinematic'"):
        evo.EvolutionConfig(dynamic, 2, values)
    broken = tmp_path / "neat.cfg"
    broken.write_text(evo.NEAT_CONFIG.read_text().replace("[DefaultStagnation]", "[Other]"))
    with pytest.raises(ConfigError, match=r"unknown section \[Other\]"):
        evo.read_neat_file(broken)
    with pytest.raises(ConfigError, match="No such file"):
        evo.read_neat_file(tmp_path / "missing.cfg")


def test_the_config_hash_follows_every_value():
    ev = evolution()
    assert evolution().config_hash() == ev.config_hash()
    assert evolution(pop=7).config_hash() != ev.config_hash()
    assert evolution(weight_mutate_rate="0.5").config_hash() != ev.config_hash()
    other = evo.EvolutionConfig(evaluation(cycles=E + 1), 3, ev.neat)
    assert other.config_hash() != ev.config_hash()
    assert ev.to_dict()["neat"]["NEAT"]["pop_size"] == "6"
