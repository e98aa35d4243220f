"""The reliability promises of docs/reliability.md, each small: metrics are never lost
whatever the worker count, bad input is one line + exit 2 + nothing written, nothing on a
load path unpickles, test servers listen on 127.0.0.1, long runs stay healthy (bench/soak.py
at small size), and docs/reliability.md cites only tests that exist."""

from __future__ import annotations

import ast
import os
import re
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from reproduce import table1, tracking
from reproduce.parallel import load_result, save_result
from reproduce.runner import run_one

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from soak import soak  # noqa: E402


# ---------------------------------------------------------------------- MLflow from workers
@pytest.mark.parametrize("workers, runs", [(None, 4), (8, 8)], ids=["default-workers", "8"])
def test_every_metric_sent_is_logged_whatever_the_worker_count(
    server, tmp_path, monkeypatch, capfd, workers, runs
):
    """Workers only compute and store; the parent alone logs (after the runs), so the store
    has one writer at any worker count. Every point sent arrives, none is dropped."""
    from mlflow import MlflowClient

    url, folder = server
    sent: Counter = Counter()
    original = tracking._Logger.log_metrics

    def counting(self, run_id, points):
        sent.update((run_id, k) for k, v, _ in points if tracking._finite(v))
        original(self, run_id, points)

    monkeypatch.setattr(tracking._Logger, "log_metrics", counting)
    # the drawings are not what is tested here (test_reproduce_mlflow.py checks artifacts)
    monkeypatch.setattr(tracking, "stage_run_artifacts", lambda result, folder: [])
    monkeypatch.setenv("MLFLOW_TRACKING_URI", url)
    monkeypatch.chdir(tmp_path)
    name = f"table1-w{workers}"
    argv = ["--runs", str(runs), "--cycles", "100", "--baseline-runs", "0", "--no-progress"]
    argv += ["--out", "out", "--set", "record_every=1"]
    if workers:
        argv += ["--workers", str(workers)]
    table1.main(argv)
    client = MlflowClient(tracking_uri=url)
    exp = client.get_experiment_by_name("table1")
    stored = client.search_runs([exp.experiment_id], filter_string="attributes.status = 'FINISHED'")
    ids = {run_id for run_id, _ in sent}
    assert len(ids) == runs + 1  # the nested runs and their parent
    assert {r.info.run_id for r in stored} >= ids
    for (run_id, key), count in sent.items():
        assert len(client.get_metric_history(run_id, key)) == count, (name, key)
    assert sum(sent.values()) > runs * 100
    log = (folder / "server.log").read_text() + capfd.readouterr().err
    assert "database is locked" not in log


# ---------------------------------------------------------------------- determinism
def test_stored_runs_are_bit_identical_across_processes(tmp_path):
    """A run stored by a fresh interpreter equals the same run made here (records, network
    checkpoint bytes, Table 1); the pool tests compare spawned workers with this process."""
    import subprocess

    from reproduce.config import ExperimentConfig

    cfg = ExperimentConfig(cycles=150)
    code = (
        "import sys; from reproduce.config import ExperimentConfig as E;"
        "from reproduce.runner import run_one; from reproduce.parallel import save_result;"
        "save_result(run_one(E(cycles=150), 2), sys.argv[1])"
    )
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "a")], check=True, timeout=300)
    here = run_one(cfg, 2)
    save_result(here, tmp_path / "b")
    there = load_result(next((tmp_path / "a").glob("*.json")))
    assert there.table1 == here.table1 and there.events == here.events
    for k, v in here.records.to_arrays().items():
        assert np.array_equal(v, there.records.to_arrays()[k]), k
    (a,) = (tmp_path / "a").glob("*.safetensors")
    (b,) = (tmp_path / "b").glob("*.safetensors")
    assert a.read_bytes() == b.read_bytes()


# ---------------------------------------------------------------------- bad input
MAPS = {
    "truncated": ("2D-Map\nNumLines: 4\nLINES\n0 0 1000 0\n0 0 10", "expected 4 numbers"),
    "binary": (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x01\xff", "binary content"),
    "missing-sections": ("2D-Map\nMinPos: 0 0\nMaxPos: 10 10\n", "nothing to map"),
    "unparsable-number": ("2D-Map\nLINES\n0 0 1000 O\n", "not a number"),
    "absurd-coordinates": ("2D-Map\nLINES\n0 0 1e12 0\n", "finite coordinate"),
}


@pytest.mark.parametrize("kind", sorted(MAPS))
def test_a_bad_map_is_one_line_exit_2_and_nothing_written(kind, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    content, needle = MAPS[kind]
    path = tmp_path / "bad.map"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(SystemExit) as stop:
        table1.main(["--map", "bad.map", "--out", "o", "--runs", "1"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("table1.py: error: --map") and needle in err
    assert [p.name for p in tmp_path.iterdir()] == ["bad.map"]  # no out folder, no mlflow.db


@pytest.mark.parametrize(
    "override, needle",
    [
        ("cycels=5", "cycels"),
        ("network.eta_A=0.1", "network.eta_A"),
        ("netwrok.eta_a=0.1", "netwrok"),
        ("network.prune_threshold=-1", "network.prune_threshold"),
        ("network.max_neurons=3", "max_neurons"),
        ("coding.rate_decay=1.5", "rate_decay"),
        ("physics_hz=abc", "physics_hz"),
    ],
)
def test_a_mistyped_or_out_of_range_key_is_one_line_exit_2(
    override, needle, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as stop:
        table1.main(["--set", override, "--out", "o"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- security
LOAD_PATHS = ["growsnn_torch", "sim", "reproduce"]
UNSAFE = re.compile(
    r"\bimport pickle\b|\bpickle\.|\bcloudpickle\b|\bdill\b|\bjoblib\b|\bmarshal\b|\bshelve\b"
    r"|(?<!\w)torch\.load\(|allow_pickle\s*=\s*True|yaml\.load\(|\beval\(|\bexec\("
)


def test_no_load_path_can_unpickle_or_execute_code():
    """Checkpoints, run results, run checkpoints and maps are read with safetensors, JSON,
    numpy without pickle and a text parser: nothing in the packages unpickles or evals."""
    hits = []
    for pkg in LOAD_PATHS:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                if UNSAFE.search(line.split("#", 1)[0]):
                    hits.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert hits == []


def test_a_stored_result_with_an_object_array_is_refused(tmp_path):
    """np.load without allow_pickle: an .npz carrying a pickled object array does not load."""
    from reproduce.config import ExperimentConfig

    r = run_one(ExperimentConfig(cycles=20, controller="braitenberg"), 0)
    path = save_result(r, tmp_path)
    arrays = r.records.to_arrays() | {"cycle.reward": np.array([{"x": 1}], dtype=object)}
    np.savez(tmp_path / r.files["records"].name, **arrays)
    with pytest.raises(ValueError, match="allow_pickle"):
        load_result(path)


def test_every_server_the_tests_start_listens_on_localhost_only():
    """mlflow servers (and a local Ray) started by tests or code bind 127.0.0.1."""
    for path in sorted((ROOT / "tests").glob("*.py")) + [ROOT / "reproduce" / "executors.py"]:
        text = path.read_text(encoding="utf-8")
        assert "0.0.0.0" not in text.replace('"0.0.0.0" not in', ""), path
        for m in re.finditer(r'"--host",\s*"([^"]+)"', text):
            assert m.group(1) == "127.0.0.1", path
        if '"mlflow", "server"' in text:
            assert '"--host", "127.0.0.1"' in text, path
    ray = (ROOT / "reproduce" / "executors.py").read_text(encoding="utf-8")
    assert '_node_ip_address="127.0.0.1"' in ray


# ---------------------------------------------------------------------- long runs
@pytest.mark.parametrize("mode", ["random", "plus", "minus"])
def test_soak_at_small_size_stays_finite_valid_and_under_the_ceiling(mode):
    """bench/soak.py's own code, 3000 cycles instead of 10^6 (figures: docs/reliability.md)."""
    doc = soak(mode, cycles=3000, seed=1, max_neurons=17, max_axons=60, check_every=500)
    assert doc["invariant_checks"] == 6
    assert doc["peak"]["neurons"] <= 17 and doc["peak"]["axons"] <= 60
    assert doc["ceiling_events"] <= 1
    if mode == "random":
        assert doc["ceiling_events"] == 1  # the ceiling was reached, logged once, run went on


# ---------------------------------------------------------------------- the doc
DOC = ROOT / "docs" / "reliability.md"
TEST_REFS = re.findall(r"(test_\w+\.py)::(test_\w+)", DOC.read_text(encoding="utf-8"))


def test_reliability_doc_cites_tests():
    assert len(TEST_REFS) >= 20


@pytest.mark.parametrize("test_file", sorted({file for file, _ in TEST_REFS}))
def test_every_test_cited_by_the_reliability_doc_exists(test_file):
    tree = ast.parse((ROOT / "tests" / test_file).read_text(encoding="utf-8"))
    defined = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    cited = {name for file, name in TEST_REFS if file == test_file}
    assert cited <= defined, f"docs/reliability.md cites {sorted(cited - defined)} in {test_file}"


def test_the_soak_figures_in_the_doc_come_from_a_full_size_run():
    text = DOC.read_text(encoding="utf-8")
    assert "1000000 cycles" in text or "10^6 cycles" in text
    assert os.path.basename("bench/soak.py") in text
