"""reproduce/search.py: the real script at tiny size (a study that is reproducible and
continues where it stopped), the check of the training runs, and the score. (Its one-line
refusals of held-out seeds and validation worlds: tests/test_reproduce_scripts.py.)"""

from __future__ import annotations

import json
import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import optuna
import pytest
from scriptkit import finish, start_script

from reproduce import search
from reproduce.config import ConfigError, ExperimentConfig
from reproduce.runner import RunResult

TINY = ["--cycles", "150", "--worlds", "1", "--seeds", "1", "--broken-seeds", "1"]
TINY += ["--workers", "1", "--no-mlflow"]
TINY += ["--no-progress", "--set", "physics=kinematic"]


def study(tmp_path: Path, name: str, trials: int) -> list[dict]:
    out = tmp_path / name
    env = dict(os.environ)
    finish(
        start_script("search", [*TINY, "--trials", str(trials), "--out", str(out)], tmp_path, env)
    )
    return json.loads((out / "search.json").read_text())["trials"]


def test_a_study_is_reproducible_and_continues_where_it_stopped(tmp_path):
    whole = study(tmp_path, "whole", 3)
    assert [t["trial"] for t in whole] == [0, 1, 2]
    assert len({json.dumps(t["keys"], sort_keys=True) for t in whole}) == 3  # three proposals
    assert set(whole[0]["keys"]) == set(search.SPACE)
    base = ExperimentConfig().with_overrides(["physics=kinematic"])
    assert whole[0]["keys"] == pytest.approx(search.default_values(base))  # (JSON's floats)
    assert all("sonar_late_share" in t["metrics"] for t in whole)  # the broken runs ran
    first = study(tmp_path, "parts", 2)
    assert first == whole[:2]
    assert study(tmp_path, "parts", 3) == whole  # the same study, one trial more


def test_continuing_a_study_with_another_score_is_refused_with_one_line(tmp_path, capsys):
    out = tmp_path / "capped"
    study(tmp_path, "capped", 1)
    with pytest.raises(SystemExit) as stop:
        search.main([*TINY, "--trials", "2", "--crash-cap", "5", "--out", str(out)])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "crash_cap=5: study 'robot' was scored with 0" in err
    assert len(json.loads((out / "search.json").read_text())["trials"]) == 1  # untouched


def test_a_trial_cut_short_is_asked_for_again_with_its_keys(tmp_path):
    db = tmp_path / "search.db"
    s = search.open_study(db, "robot")
    index, trial = search.next_trial(s, seed=1000)
    assert index == 0
    again = search.open_study(db, "robot")  # as a new process finds it
    index2, trial2 = search.next_trial(again, seed=1000)
    assert index2 == 0 and trial2.params == trial.params and trial2.number != trial.number
    states = [t.state for t in again.get_trials(deepcopy=False)]
    assert states[0] == optuna.trial.TrialState.FAIL


def test_the_first_trial_is_the_robot_experiments_own_configuration():
    base = ExperimentConfig()
    values = search.default_values(base)
    assert set(values) == set(search.SPACE)
    for key, value in values.items():
        dim = search.SPACE[key]
        assert value in dim.choices if dim.choices else dim.low <= value <= dim.high, key
    assert search.trial_config(base, values).config_hash() == base.config_hash()


def test_check_training_runs():
    search.check_training_runs([100, 101], ["office", "gen:0", "gen:999"])
    with pytest.raises(ConfigError, match="seed 99 is held out"):
        search.check_training_runs([99, 100], ["office"])


def _result(reward: float, crashes: int, hidden: int, learned: int) -> RunResult:
    extra = {"hidden_neurons": hidden, "inhibitory_axons_learned": learned}
    extra |= {"reward_improved": reward > 0.1, "crashes_fell": crashes < 5}
    table1 = {"average_reward": reward, "crashes": crashes, "extra": extra}
    return RunResult(ExperimentConfig(cycles=10), 0, None, table1, None, [])


def test_the_broken_runs_are_the_office_runs_with_a_front_sonar_dead_from_half_the_run():
    office = search.trial_config(ExperimentConfig(cycles=400), {"network.eta_a": 0.1})
    broken = search.broken_configs(office, office.cycles)
    assert len(broken) == len(search.BROKEN_SONARS)
    for config, sonar in zip(broken.values(), search.BROKEN_SONARS, strict=True):
        (fault,) = config.env.faults
        assert (fault.sonar, fault.kind, fault.from_cycle) == (sonar, "dead", 200)
        assert config.network == office.network and config.env.world == office.env.world


def _rewards(seed: int, late: float) -> RunResult:
    reward = np.zeros(40)
    reward[-10:] = late
    records = SimpleNamespace(cycle={"reward": reward})
    return RunResult(ExperimentConfig(cycles=40), seed, records, {}, None, [])  # type: ignore[arg-type]


def test_the_sonar_share_is_the_broken_runs_late_reward_over_their_twins():
    intact = [_rewards(1000, 0.4), _rewards(1001, 0.2)]
    broken = [_rewards(1000, 0.1), _rewards(1001, 0.2), _rewards(1000, 0.3)]
    assert search.sonar_share(broken, intact) == pytest.approx(0.6 / 1.0)


def test_the_score_is_reward_less_the_crash_cost():
    results = [_result(0.2, 10, 1, 0), _result(0.4, 2, 3, 2)]
    got = search.score(results, crash_cost=0.01)
    assert got["score"] == pytest.approx(0.3 - 0.06)
    assert got["crashes"] == 6 and got["hidden_neurons"] == 2
    assert got["learned_inhibition_fraction"] == 0.5 and got["reward_improved_fraction"] == 1.0
    assert got["crash_rate_fell_fraction"] == 0.5


def test_a_crash_cap_keeps_one_stuck_robot_from_deciding_the_score():
    """One robot stuck at a wall (hundreds of crashes) outweighed a whole trial's reward; with
    a cap its crashes count as the cap in the score, while ``crashes`` stays the true mean."""
    stuck = [_result(0.2, 3, 1, 0), _result(0.2, 5, 1, 0), _result(0.0, 790, 1, 0)]
    assert search.score(stuck, crash_cost=0.01)["score"] == pytest.approx(0.4 / 3 - 2.66)
    capped = search.score(stuck, crash_cost=0.01, crash_cap=50)
    assert capped["score"] == pytest.approx(0.4 / 3 - 0.01 * (3 + 5 + 50) / 3)
    assert capped["crashes"] == pytest.approx(798 / 3)
    # under the cap nothing changes
    calm = [_result(0.2, 10, 1, 0), _result(0.4, 2, 3, 2)]
    assert search.score(calm, 0.01, crash_cap=50) == search.score(calm, 0.01)


def test_a_study_is_refused_with_another_objective(tmp_path):
    """A study's trials compare only if each was scored on the same runs and terms: the
    first command keeps its objective with the study, a later one with other values stops
    with one line naming the value and the study's."""
    objective = {"seeds": [1000, 1001], "crash_cost": 0.01, "crash_cap": 0}
    s = search.open_study(tmp_path / "search.db", "robot")
    search.check_objective(s, objective)
    again = search.open_study(tmp_path / "search.db", "robot")
    search.check_objective(again, objective)  # the same: accepted
    with pytest.raises(ConfigError, match=r"crash_cap=50: study 'robot' was scored with 0"):
        search.check_objective(again, objective | {"crash_cap": 50})
    with pytest.raises(ConfigError, match=r"seeds=\[1000\]: study 'robot' was scored with"):
        search.check_objective(again, objective | {"seeds": [1000]})
    other = search.open_study(tmp_path / "search.db", "capped")  # another --study: its own
    search.check_objective(other, objective | {"crash_cap": 50})


def test_the_negative_threshold_is_drawn_within_reach_of_eq_10():
    """θ_R⁻ is drawn as the sustained punishment θ_R⁻ (1 − δ_R): a held contact's −0.2 per
    cycle brings Eq. 10's R down to −0.2 / (1 − δ_R) at most, so every draw is reachable."""
    base = ExperimentConfig()
    dim = search.SPACE[search.SUSTAINED_PUNISHMENT]
    assert "network.theta_R_negative" not in search.SPACE
    assert dim.high == pytest.approx(0.2, rel=1e-12)  # the defaults' own, at the edge of reach
    got = search.trial_config(
        base, {search.SUSTAINED_PUNISHMENT: 0.05, "network.reward_potential_decay": 0.95}
    )
    assert got.network.theta_R_negative == pytest.approx(1.0)
    assert got.network.reward_potential_decay == 0.95
    alone = search.trial_config(base, {search.SUSTAINED_PUNISHMENT: 0.1})
    decay = base.network.reward_potential_decay
    assert alone.network.theta_R_negative == pytest.approx(0.1 / (1 - decay))
    for decay in (0.9, 0.99, 0.999):
        reach = 0.2 / (1 - decay)
        keys = {search.SUSTAINED_PUNISHMENT: dim.high, "network.reward_potential_decay": decay}
        assert search.trial_config(base, keys).network.theta_R_negative <= reach * (1 + 1e-12)
