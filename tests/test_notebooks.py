"""The ablation notebooks in ``notebooks/`` run end to end at tiny size: parameters injected into
the ``parameters``-tagged cell, executed with nbclient in a tmp folder against a fresh sqlite
MLflow store; their runs are in the store and their figures are written. Plus the dip/recovery
measure of the broken-sensor notebook on hand-made curves."""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from reproduce.notebook_utils import fault_response, stack_curve, trailing_rate, window_mean

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
README = NOTEBOOKS / "README.md"
TINY = {"cycles": 200, "seeds": 2, "workers": 1}
#: notebook -> (parameter overrides beyond TINY, variants it runs, figure files it writes)
CASES = {
    "local_inhibition": ({}, 2, ["local_inhibition.png"]),
    "reward_variants": ({}, 3, ["reward_variants.png"]),
    # a 2 x 2 grid
    "sensitivity": ({"theta_R_scale": [1.0, 2.0], "eta_scale": [1.0, 2.0]}, 4, ["sensitivity.png"]),
    # 600 cycles, so that every window of the dip measure has points
    "broken_sensor": (
        {"cycles": 600},
        2,
        ["broken_sensor.png", "broken_sensor_difference.png"],
    ),
}


def test_every_notebook_is_tested():
    assert {p.stem for p in NOTEBOOKS.glob("*.ipynb")} == set(CASES)


def test_notebooks_start_with_a_parameters_cell():
    nbformat = pytest.importorskip("nbformat")
    for name in CASES:
        nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
        first = [c for c in nb.cells if c.cell_type == "code"][0]
        assert "parameters" in first.metadata.get("tags", []), name
        for key in ("cycles", "seeds", "workers", "out_dir", "tracking_uri", "experiment"):
            assert f"\n{key} = " in "\n" + first.source, (name, key)
        assert nb.cells[-1].cell_type == "markdown", f"{name}: no conclusion cell last"


def test_notebooks_have_saved_outputs_from_a_real_run():
    """The committed notebooks carry the outputs of a real (not tiny) run, and each conclusion
    names the commit that run used."""
    nbformat = pytest.importorskip("nbformat")
    commits = set()
    for name in CASES:
        nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert all(c.execution_count for c in code), f"{name}: a code cell was not executed"
        outputs = [o for c in code for o in c.outputs]
        assert not [o for o in outputs if o.output_type == "error"], name
        assert any("image/png" in o.get("data", {}) for o in outputs), f"{name}: no figure"
        text = "".join(o.get("text", "") for o in outputs)
        commit = re.search(r"git commit of this run: (\S+)", text)
        assert commit, f"{name}: the commit is not printed"
        assert commit.group(1) in nb.cells[-1].source, f"{name}: conclusion lacks the commit"
        assert nb.metadata["growsnn"]["commit"] == commit.group(1), f"{name}: stamp differs"
        commits.add(commit.group(1))
        cycles = re.search(r"^cycles = (\d+)", code[0].source, re.M)
        assert cycles and int(cycles.group(1)) >= 2000, f"{name}: saved at tiny size"
        assert (NOTEBOOKS / "figures" / CASES[name][2][0]).is_file(), f"{name}: figure missing"
    # notebooks/README.md names the commit they all show (notebooks/execute.py stamps it)
    (stamp,) = re.findall(r"^The saved outputs show commit `([^`]+)`", README.read_text(), re.M)
    assert commits == {stamp}


def test_the_runner_refuses_an_unknown_notebook_with_one_line():
    proc = subprocess.run(
        [sys.executable, str(NOTEBOOKS / "execute.py"), "no_such_notebook"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "'no_such_notebook': no such notebook" in proc.stderr


def inject(nb, values: dict) -> None:
    """Papermill-style: the ``parameters``-tagged cell keeps its defaults, then sets ``values``
    (so a parameter not given keeps its default)."""
    (cell,) = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
    lines = [f"{k} = {v!r}" for k, v in values.items()]
    cell.source = "\n".join([cell.source, "# injected parameters", *lines])


@pytest.fixture(scope="module")
def empty_store(tmp_path_factory) -> Path:
    """A sqlite MLflow store with its tables made (that takes seconds; copying it does not)."""
    from mlflow import MlflowClient

    db = tmp_path_factory.mktemp("store") / "mlflow.db"
    MlflowClient(tracking_uri=f"sqlite:///{db}").search_experiments()
    return db


@pytest.mark.parametrize("name", list(CASES))
def test_notebook_runs_at_tiny_size(name, tmp_path, empty_store):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    import mlflow

    extra, n_variants, figures = CASES[name]
    shutil.copyfile(empty_store, tmp_path / "mlflow.db")  # this notebook's own store
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    values = {
        **TINY,
        "first_seed": 0,
        "out_dir": str(tmp_path / "out"),
        "tracking_uri": uri,
        "experiment": f"test-{name}",
        "fig_dir": str(tmp_path / "figures"),
        **extra,
    }
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    inject(nb, values)
    client = nbclient.NotebookClient(
        nb,
        timeout=600,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()  # raises CellExecutionError on any error
    errors = [o for c in nb.cells for o in c.get("outputs", []) if o.output_type == "error"]
    assert not errors

    mlflow.set_tracking_uri(uri)
    runs = mlflow.search_runs(
        experiment_names=[values["experiment"]], filter_string=f"tags.notebook = '{name}'"
    )
    parents = runs[runs["tags.mlflow.parentRunId"].isna()]
    children = runs[runs["tags.mlflow.parentRunId"].notna()]
    assert len(parents) == 1
    assert len(children) == n_variants * TINY["seeds"]
    assert set(children["tags.mlflow.parentRunId"]) == set(parents["run_id"])
    assert children["tags.variant"].nunique() == n_variants
    assert (children["tags.git_commit"] != "").all()
    for fig in figures:
        path = tmp_path / "figures" / fig
        assert path.is_file() and path.stat().st_size > 1000, fig


def _flat(value: float, steps: np.ndarray) -> np.ndarray:
    return np.full(len(steps), value)


def test_fault_response_on_hand_made_curves():
    steps = np.arange(10, 1001, 10)
    fail, window, lag = 500, 100, 50
    intact = {s: (steps, _flat(1.0, steps) + s) for s in (0, 1, 2)}
    faulty = {}
    for s in (0, 1, 2):
        v = _flat(1.0, steps) + s
        v[(steps > fail) & (steps <= 800)] -= 0.5 + 0.1 * s  # the dip, deeper for later seeds
        v[steps > 800] -= 0.1  # most of the way back
        faulty[s] = (steps, v)
    r = fault_response(faulty, intact, fail, window, lag=lag)
    assert r["windows"] == {"pre": [400, 500], "post": [550, 650], "late": [900, 1000]}
    assert r["identical_before"] == [True, True, True]
    assert r["affected"] == [True, True, True]
    assert r["per_seed"]["dip"] == pytest.approx([-0.5, -0.6, -0.7])
    assert r["per_seed"]["recovery"] == pytest.approx([0.4, 0.5, 0.6])
    assert r["per_seed"]["gap"] == pytest.approx([-0.1, -0.1, -0.1])
    assert r["mean"]["drop"] == pytest.approx(-0.6)
    assert r["mean"]["drop_intact"] == pytest.approx(0.0)
    assert r["tests"]["dip"]["p"] < 0.05  # a consistent dip over seeds
    assert r["tests"]["recovery"]["p"] < 0.05
    assert r["tests"]["gap"]["p"] is None  # no variance: undefined, not 0


def test_fault_response_notices_runs_that_differ_before_the_failure():
    steps = np.arange(1, 101)
    a = {0: (steps, np.zeros(100))}
    b = {0: (steps, np.r_[np.ones(10), np.zeros(90)])}
    r = fault_response(a, b, fail_cycle=50, window=10, lag=5)
    assert r["identical_before"] == [False]
    assert r["affected"] == [False]  # the same after the failure
    assert r["tests"]["dip"]["p"] is None  # one seed: no test


def test_window_mean_and_stack_curve():
    steps = np.array([10, 20, 30, 40])
    values = np.array([1.0, 2.0, 3.0, 4.0])
    assert window_mean(steps, values, 10, 30) == 2.5  # (lo, hi]
    assert math.isnan(window_mean(steps, values, 40, 50))
    c = stack_curve([(steps, values), (steps, values + 2.0)])
    assert c.cycles.tolist() == [10, 20, 30, 40]
    assert c.mean.tolist() == [2.0, 3.0, 4.0, 5.0]
    half = 12.706204736174698 * math.sqrt(2.0) / math.sqrt(2)  # t(0.975, 1) * sd / sqrt(n)
    assert (c.hi - c.mean) == pytest.approx([half] * 4)
    with pytest.raises(ValueError, match="different steps"):
        stack_curve([(steps, values), (steps + 1, values)])


def test_trailing_rate_of_a_cumulative_count():
    steps = np.array([100, 200, 300, 400])
    crashes = np.array([1, 1, 3, 3])  # one in the first 100 cycles, two in (200, 300]
    rate = trailing_rate(steps, crashes, window=200, per=1000)
    assert rate.tolist() == pytest.approx([10.0, 5.0, 10.0, 10.0])
    assert trailing_rate(steps, crashes, window=100, per=100).tolist() == [1, 0, 2, 0]
