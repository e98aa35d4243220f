"""reproduce/sweep.py without running anything: grid keys and values, one-line errors, the
summary statistics. (A sweep that runs, on Ray and MLflow: tests/test_reproduce_ray.py.)"""

from __future__ import annotations

import math

import pytest
from scipy import stats

from reproduce import sweep
from reproduce.config import ConfigError, ExperimentConfig

BASE = ExperimentConfig(cycles=100)


def test_keys_as_set_takes_them_or_a_field_name_of_one_section():
    assert sweep.resolve_key("network.eta_a", BASE) == "network.eta_a"
    assert sweep.resolve_key("eta_a", BASE) == "network.eta_a"
    assert sweep.resolve_key("motor_gain", BASE) == "coding.motor_gain"
    assert sweep.resolve_key("reward", BASE) == "reward"
    with pytest.raises(ConfigError, match="unknown config key 'theta_X'"):
        sweep.resolve_key("theta_X", BASE)


def test_theta_R_axis_sets_both_growth_thresholds():
    """The README's example, --grid theta_R=...: the paper's θ_R is both thresholds."""
    assert sweep.resolve_key("theta_R", BASE) == "network.theta_R"
    grid, points = sweep.parse_grid(["theta_R=0.5,1,2", "eta_a=0.01,0.05"], BASE)
    assert list(grid) == ["network.theta_R", "network.eta_a"] and len(points) == 6
    values, config = points[2]
    assert values == {"network.theta_R": 1.0, "network.eta_a": 0.01}
    assert config.network.theta_R_positive == config.network.theta_R_negative == 1.0
    assert sweep.point_label(values) == "theta_R=1.0, eta_a=0.01"
    with pytest.raises(ConfigError, match="given twice"):
        sweep.parse_grid(["theta_R=1,2", "theta_R_negative=3,4"], BASE)
    with pytest.raises(ConfigError, match="also set with --set"):
        sweep.parse_grid(["theta_R=1,2"], BASE, ["network.theta_R_positive=3"])


def test_grid_points_are_every_combination_last_axis_fastest():
    grid, points = sweep.parse_grid(
        [
            "theta_R_positive=10,20",
            "reward=run1,run3",
            'faults=[],[{"sonar":1,"kind":"dead","from_cycle":50}]',
        ],
        BASE,
    )
    assert grid["network.theta_R_positive"] == ["10", "20"]
    assert grid["faults"] == [
        "[]",
        '[{"sonar":1,"kind":"dead","from_cycle":50}]',
    ]  # commas inside [...] kept
    assert len(points) == 8
    values = [v for v, _ in points]
    assert values[0] == {"network.theta_R_positive": 10.0, "reward": "run1", "faults": []}
    assert values[1]["faults"][0]["sonar"] == 1 and values[2]["reward"] == "run3"
    assert points[-1][1].network.theta_R_positive == 20.0 and points[-1][1].env.reward == "run3"
    assert sweep.point_label(values[2]) == "theta_R_positive=10.0, reward=run3, faults=[]"


def test_a_key_added_later_is_a_grid_axis_at_the_value_its_absence_means_too():
    """A point at that value keeps the hash of the runs stored before the key existed."""
    grid, points = sweep.parse_grid(["network.prune_unfireable=false,true"], BASE)
    assert [v for v, _ in points] == [
        {"network.prune_unfireable": False},
        {"network.prune_unfireable": True},
    ]
    assert points[0][1].config_hash() == BASE.config_hash() != points[1][1].config_hash()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--grid", "theta_X=1,2"], "unknown config key 'theta_X'"),
        (["--grid", "eta_a=0.01,2"], "network.eta_a=2.0: expected a value in [0.0, 1.0]"),
        (["--grid", "eta_a=1,1.0"], "are the same configuration"),
        (["--grid", "eta_a=0.1", "--set", "network.eta_a=0.2"], "also set with --set"),
        (["--grid", "eta_a=0.1", "network.eta_a=0.2"], "network.eta_a is given twice"),
        (["--grid", "eta_a"], "expected KEY=V1,V2,..."),
        (["--grid", "eta_a=0.1,"], "an empty value"),
        ([], "give at least one axis"),
    ],
)
def test_a_bad_grid_is_one_line_and_exit_2_before_anything(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        sweep.main([*argv, "--out", str(tmp_path / "out"), "--no-mlflow"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("sweep.py: error: ") and err.count("\n") == 1 and message in err
    assert not (tmp_path / "out").exists()


def test_mean_and_95_percent_interval():
    values = [1.0, 2.0, 4.0]
    s = sweep.mean_ci(values)
    half = stats.t.ppf(0.975, 2) * stats.tstd(values) / math.sqrt(3)
    assert s == {"mean": 7 / 3, "ci95": pytest.approx(half), "min": 1.0, "max": 4.0, "n": 3}
    assert sweep.mean_ci([5.0])["ci95"] is None
