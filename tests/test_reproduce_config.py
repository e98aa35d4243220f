"""reproduce.config: full resolved JSON, strict loading, hashing, KEY=VALUE overrides."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from growsnn_torch import ControllerConfig, NetworkConfig
from reproduce.config import (
    ADDED_KEYS,
    CROSSED_OUTPUT_POSITIONS,
    ConfigError,
    ExperimentConfig,
    check_world,
    flatten,
    parse_assignment,
    robot_network,
)
from reproduce.parallel import run_many
from sim import RewardConfig, SensorFault, WanderConfig


def test_to_dict_resolves_every_field_of_every_section():
    d = ExperimentConfig().to_dict()
    json.dumps(d, allow_nan=False)  # plain JSON
    assert set(d["network"]) == set(NetworkConfig.__dataclass_fields__)
    assert set(d["coding"]) == set(ControllerConfig.__dataclass_fields__)
    for key in ("reward_config", "drive"):
        assert d[key] and all(not isinstance(v, dict) for v in d[key].values())
    for key in ("cycles", "controller", "world", "reward", "sonar_noise_std_m", "faults", "sonars"):
        assert key in d
    assert d["cycles"] == 20000 and d["controller"] == "growsnn" and d["reward"] == "run3"
    assert d["record_every"] == 1


def test_round_trip_and_hash():
    c = ExperimentConfig(
        cycles=300, env=WanderConfig(faults=(SensorFault(1, "dead", 100),), start_pose=(1, 2, 0))
    )
    back = ExperimentConfig.from_dict(json.loads(json.dumps(c.to_dict())))
    assert back == c
    assert back.config_hash() == c.config_hash()
    assert len(c.config_hash()) == 64
    assert c.replace(cycles=301).config_hash() != c.config_hash()
    assert ExperimentConfig.from_dict(ExperimentConfig().to_dict()) == ExperimentConfig()
    # an empty stored form is one from before any added key: those keys read as their absence
    assert ExperimentConfig.from_dict({}) == ExperimentConfig().replace(physics="dynamic")


@pytest.mark.parametrize(
    "data, key",
    [
        ({"nope": 1}, "nope"),
        ({"network": {"eta": 0.1}}, "network.eta"),
        ({"coding": {"gain": 1.0}}, "coding.gain"),
        ({"reward_config": {"x": 1}}, "reward_config.x"),
        ({"faults": [{"sonar": 1, "kind": "dead", "from_cycle": 3, "when": 2}]}, "faults.when"),
    ],
)
def test_from_dict_refuses_unknown_keys_in_one_line(data, key):
    with pytest.raises(ConfigError) as err:
        ExperimentConfig.from_dict(data)
    text = str(err.value)
    assert "\n" not in text and repr(key) in text


def test_overrides_set_nested_keys_with_json_values():
    c = ExperimentConfig().with_overrides(
        [
            "network.eta_a=0.02",
            "coding.motor_gain=1.0",
            "network.local_inhibition=false",
            "cycles=500",
            "coding.sensor_near_range=null",
            'faults=[{"sonar": 2, "kind": "stuck", "from_cycle": 50}]',
            "controller=braitenberg",
            "reward_config.slow_penalty=0.1",
            "sonars=[1, 3, 4, 6, 10, 13]",
            "network.output_positions=[0.6667, 0.3333, 0, 1]",
        ]
    )
    assert c.network.eta_a == 0.02 and c.coding.motor_gain == 1.0
    assert c.network.local_inhibition is False and c.cycles == 500
    assert c.env.faults == (SensorFault(2, "stuck", 50),) and c.controller == "braitenberg"
    assert c.env.reward_config.slow_penalty == 0.1
    assert c.env.sonars == (1, 3, 4, 6, 10, 13) and c.env.max_cycles == c.cycles == 500
    assert c.network.output_positions == (0.6667, 0.3333, 0.0, 1.0)
    assert c.network.input_positions is None
    assert parse_assignment("world = x.map") == ("world", "x.map")
    assert parse_assignment("network.local_inhibition=False") == ("network.local_inhibition", False)


@pytest.mark.parametrize(
    "text, needle",
    [
        ("network.eta_a=5", "network.eta_a"),
        ("network.eta_a=fast", "network.eta_a"),
        ("network.nope=1", "network.nope"),
        ("coding.rate_decay=1.5", "coding.rate_decay"),
        ("coding.num_sensors=4", "coding.num_sensors"),
        ("drive.lin_accel=-1", "drive.lin_accel"),
        ("reward_config.activity_window=0", "reward_config.activity_window"),
        ("cycles=0", "cycles"),
        ("cycles=1.5", "cycles"),
        ("record_every=0", "record_every"),
        ("controller=human", "controller"),
        ("reward=run4", "reward"),
        ("world=office.txt", "world"),
        ("physics_hz=55", "physics_hz"),
        ("network=3", "network"),
        ("cycles.x=3", "cycles.x"),
        ("bogus=1", "bogus"),
        ("cycles", "KEY=VALUE"),
        ('faults=[{"sonar": 9, "kind": "dead", "from_cycle": 1}]', "sonar"),
        ("network.n_inputs=10", "n_inputs"),
        ("sonars=[1, 3, 4, 6, 10]", "sonars"),
        ("sonars=[1, 3, 4, 6, 10, 16]", "sonars"),
        ("sonars=3", "sonars"),
        ("network.output_positions=[0, 1]", "output_positions"),
        ("network.input_positions=[2]", "input_positions"),
    ],
)
def test_bad_overrides_raise_one_line_naming_the_key(text, needle):
    with pytest.raises(ConfigError) as err:
        ExperimentConfig().with_overrides([text])
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_flatten_gives_dotted_keys():
    flat = flatten(ExperimentConfig().to_dict())
    assert flat["network.eta_a"] == robot_network().eta_a
    assert flat["network.output_positions"] == list(CROSSED_OUTPUT_POSITIONS)
    assert "coding.motor_gain" in flat and "drive.track_m" in flat
    assert flat["faults"] == []


# ---------------------------------------------------------------------- stored runs and results
FIXTURE = Path(__file__).resolve().parent / "fixtures" / "stored_runs"
REFERENCE = Path(__file__).resolve().parents[1] / "reproduce" / "reference"


def _stored_run() -> tuple[Path, dict]:
    (path,) = sorted((FIXTURE / "runs").glob("*.json"))
    return path, json.loads(path.read_text(encoding="utf-8"))


def test_a_config_stored_before_the_sections_loads_and_hashes_as_stored():
    path, doc = _stored_run()
    config = ExperimentConfig.from_dict(doc["config"])
    assert config.to_dict() == doc["config"]
    assert config.config_hash() == doc["config_hash"] == path.stem.rpartition("_")[0]
    built = ExperimentConfig(
        cycles=30,
        controller="braitenberg",
        env=WanderConfig(
            reward="run2",
            faults=(SensorFault(1, "dead", 10),),
            sonar_noise_std_m=0.01,
            start_pose=(1.0, 0.5, 0.25),
            reward_config=RewardConfig(slow_penalty=0.2),
        ),
    )
    assert built == config and built.config_hash() == doc["config_hash"]
    assert config.env.max_cycles == 30 and config.env.faults == (SensorFault(1, "dead", 10),)


def test_a_run_stored_before_the_sections_is_reused_and_still_reproduced(tmp_path):
    path, doc = _stored_run()
    shutil.copytree(FIXTURE / "runs", tmp_path / "old" / "runs")
    config = ExperimentConfig.from_dict(doc["config"])
    reused = run_many([(config, doc["seed"])], tmp_path / "old", workers=1, progress=False)
    assert (reused.ran, reused.skipped) == (0, 1)
    assert reused.results[0].table1 == doc["table1"]
    fresh = run_many([(config, doc["seed"])], tmp_path / "new", workers=1, progress=False)
    assert (fresh.ran, fresh.skipped) == (1, 0)
    assert fresh.results[0].table1 == doc["table1"]
    old, new = reused.results[0].records, fresh.results[0].records
    for k, column in old.cycle.items():
        assert np.array_equal(column, new.cycle[k], equal_nan=True), k


@pytest.mark.parametrize("name", sorted(p.name for p in REFERENCE.glob("*.json")))
def test_every_reference_config_loads_unchanged_with_its_stored_hash(name):
    doc = json.loads((REFERENCE / name).read_text(encoding="utf-8"))
    pairs = [(doc["config"], doc["config_hash"])] if "config" in doc else []
    pairs += [(c, doc["config_hashes"][k]) for k, c in doc.get("configs", {}).items()]
    assert pairs, name
    for data, stored_hash in pairs:
        config = ExperimentConfig.from_dict(data)
        assert config.to_dict() == data and config.config_hash() == stored_hash


def test_a_key_added_later_is_left_out_at_the_value_its_absence_means():
    """``physics`` came after runs were stored without it: at "dynamic" (what those runs ran)
    the stored form and the hash stay as they were; any other value is written, and a stored
    form without the key reads as "dynamic" whatever today's default is."""
    assert ADDED_KEYS["physics"] == "dynamic"
    dynamic = ExperimentConfig(env=WanderConfig(physics="dynamic"))
    assert "physics" not in dynamic.to_dict()
    kinematic = dynamic.with_overrides(["physics=kinematic"])
    assert kinematic.env.physics == "kinematic"
    assert kinematic.to_dict()["physics"] == "kinematic"
    assert kinematic.config_hash() != dynamic.config_hash()
    assert ExperimentConfig.from_dict(kinematic.to_dict()) == kinematic
    stored = dynamic.to_dict()
    assert ExperimentConfig.from_dict(stored).env.physics == "dynamic"
    assert kinematic.replace(physics="dynamic") == dynamic
    assert ExperimentConfig().env.physics == "kinematic"  # the robot experiment's default


def test_the_scripts_build_on_the_experiments_defaults():
    """What a script runs without flags is :class:`ExperimentConfig`'s default (kinematic
    physics), not a stored form's reading of the keys it leaves out."""
    from reproduce import cli, table1

    parser, args = cli.parse_args(table1.Args, ["--no-mlflow"], "table1.py", "doc")
    assert cli.experiment_config(parser, args) == ExperimentConfig()


def test_a_generated_office_is_a_world_the_experiments_accept():
    config = ExperimentConfig().with_overrides(["world=gen:3"])
    assert config.env.world == "gen:3" and config.to_dict()["world"] == "gen:3"
    check_world("gen:3:clutter=0.5")  # loaded now, so that a bad spec fails before any run
    with pytest.raises(ConfigError) as bad:
        check_world("gen:x")
    assert "gen:x" in str(bad.value) and "\n" not in str(bad.value)
    with pytest.raises(ConfigError, match="world='nowhere'"):
        ExperimentConfig().with_overrides(["world=nowhere"])
