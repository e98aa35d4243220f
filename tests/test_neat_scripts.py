"""reproduce/neat_baseline.py and reproduce/neat_vs_growth.py run as the user runs them, at tiny
size: their files and MLflow runs, the same genomes as in this process, reuse and resume of
stored runs (table1.py's included), one-line errors with exit 2, --dry-run."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from scriptkit import finish, start_script

from reproduce import evolution as evo
from reproduce.config import ExperimentConfig

# 2 seeds x 2 generations x 4 genomes x 40 cycles
TINY = ["--seeds", "2", "--generations", "2", "--population", "4", "--evaluation-cycles", "40"]


def environ(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"}
    return {**env, **extra}


def script(name: str, args: list[str], cwd: Path, **env: str) -> tuple[str, str]:
    return finish(start_script(name, args, cwd, environ(**env)))


def tiny_evolution() -> evo.EvolutionConfig:
    """The configuration the TINY flags give, built here."""
    values = evo.read_neat_file(evo.NEAT_CONFIG)
    values["NEAT"]["pop_size"] = "4"
    evaluation = ExperimentConfig.from_dict({"cycles": 40, "physics": "kinematic"})
    return evo.EvolutionConfig(evaluation, 2, values)


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    """neat_baseline.py at TINY size on two workers, tracked in a sqlite store."""
    tmp = tmp_path_factory.mktemp("neat_baseline")
    uri = f"sqlite:///{tmp / 'mlflow.db'}"
    out, err = script("neat_baseline", [*TINY, "--workers", "2", "--out", "out"], tmp,
                      MLFLOW_TRACKING_URI=uri)  # fmt: skip
    return tmp, uri, out, err


def test_neat_baseline_writes_its_runs_and_the_same_genomes_as_this_process(baseline, tmp_path):
    tmp, _, out, err = baseline
    doc = json.loads((tmp / "out" / "neat_baseline.json").read_text())
    ev = tiny_evolution()
    assert doc["config_hash"] == ev.config_hash() and doc["config"] == ev.to_dict()
    assert doc["seeds"] == [0, 1] and doc["neat_runs"] == {"ran": 2, "reused": 0}
    assert [r["robot_cycles"] for r in doc["runs"]] == [2 * 4 * 40] * 2
    assert len(doc["curves"]["reward"]["cycles"]) == 2
    assert (tmp / "out" / "neat_baseline.png").stat().st_size > 0
    assert "NEAT runs of 2 generations x 4 genomes x 40 cycles" in err
    assert "final best genome's reward per cycle" in out
    for seed in (0, 1):
        folder = evo.run_folder(tmp / "out", ev, seed)
        stored = evo.load_run(folder)
        assert sorted(p.name for p in folder.iterdir()) == sorted(
            [evo.RESULT_FILE, evo.GENERATIONS_FILE, evo.BEST_GENOME_FILE]
        )
        mine = evo.load_run(Path(evo.run_seed(ev, seed, tmp_path / str(seed))).parent)
        assert mine.best["best_genome"] == stored.best["best_genome"]  # another process
        assert [r["best_fitness"] for r in mine.rows] == [r["best_fitness"] for r in stored.rows]


def test_neat_baseline_tracks_a_parent_and_one_nested_run_per_seed(baseline):
    from mlflow import MlflowClient

    _, uri, _, _ = baseline
    client = MlflowClient(uri)
    experiment = client.get_experiment_by_name("neat_baseline")
    runs = client.search_runs([experiment.experiment_id])
    parents = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    nested = [r for r in runs if "mlflow.parentRunId" in r.data.tags]
    assert len(parents) == 1 and len(nested) == 2
    parent = parents[0]
    assert parent.data.params["neat.NEAT.pop_size"] == "4"
    assert parent.data.params["evaluation_cycles"] == "40"
    assert "final_best_reward.mean" in parent.data.metrics
    for run in nested:
        assert run.data.tags["mlflow.parentRunId"] == parent.info.run_id
        assert run.data.tags["controller"] == "neat" and run.info.status == "FINISHED"
        history = client.get_metric_history(run.info.run_id, "best_reward")
        assert [m.step for m in history] == [0, 1]
        names = {a.path for a in client.list_artifacts(run.info.run_id)}
        assert names == {evo.BEST_GENOME_FILE, evo.GENERATIONS_FILE}


def test_neat_baseline_reuses_finished_runs_and_resumes_an_unfinished_one(baseline, tmp_path):
    tmp, _, _, _ = baseline
    out, _ = script("neat_baseline", [*TINY, "--out", "out", "--no-mlflow"], tmp)
    assert "ran 0 NEAT runs, reused 2" in out
    ev = tiny_evolution()
    folder = evo.run_folder(tmp_path / "out", ev, 0)
    evo.run_seed(ev, 0, folder, generations=1)  # stopped after one generation
    args = [*TINY, "--seeds", "1", "--out", "out", "--no-mlflow", "--resume"]
    out, _ = script("neat_baseline", args, tmp_path)
    assert "ran 1 NEAT runs, reused 0" in out
    resumed = evo.load_run(folder)
    original = evo.load_run(evo.run_folder(tmp / "out", ev, 0))
    assert resumed.best["best_genome"] == original.best["best_genome"]
    assert [r["mean_fitness"] for r in resumed.rows] == [r["mean_fitness"] for r in original.rows]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--population", "1"], "argument --population: 1 is below 2"),
        (["--neat-config", "missing.cfg"], "--neat-config 'missing.cfg': NEAT config"),
        (["--set", "network.eta_a=0.1"], "network.eta_a does not apply to NEAT genomes"),
        (["--set", "physics=dynamic"], "expected 'kinematic'"),
        (["--world", "gen:x"], "--world 'gen:x'"),
    ],
)
def test_neat_baseline_refuses_bad_input_in_one_line(tmp_path, args, message):
    proc = start_script("neat_baseline", [*TINY, *args, "--no-mlflow"], tmp_path, environ())
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, err
    assert message in err and err.count("\n") == 1 and err.startswith("neat_baseline.py: error")
    assert not (tmp_path / "out").exists()


def test_neat_baseline_refuses_a_neat_config_with_a_seed(tmp_path):
    cfg = tmp_path / "seeded.cfg"
    cfg.write_text(evo.NEAT_CONFIG.read_text().replace("[NEAT]\n", "[NEAT]\nseed = 4\n"))
    proc = start_script("neat_baseline", [*TINY, "--neat-config", str(cfg), "--no-mlflow"],
                        tmp_path, environ())  # fmt: skip
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and "seed = 4 in [NEAT]; expected none" in err


def test_neat_baseline_dry_run_prints_the_plan_and_writes_nothing(tmp_path):
    out, err = script("neat_baseline", [*TINY, "--dry-run", "--no-mlflow"], tmp_path)
    doc = json.loads(out)
    assert doc["config"] == tiny_evolution().to_dict()
    (neat,) = doc["others"]
    assert neat["label"] == "NEAT" and neat["seeds"] == [0, 1] and neat["reused"] == 0
    assert doc["runs"] == 0 and "2 NEAT runs of 2 generations" in err
    assert list(tmp_path.iterdir()) == []


def test_neat_vs_growth_reuses_table1s_runs_and_writes_the_comparison(tmp_path):
    growth = ["--cycles", "300", "--no-mlflow", "--no-progress", "--out", "out"]
    script("table1", ["--runs", "2", "--baseline-runs", "0", "--set", "physics=kinematic",
                      "--workers", "2", *growth], tmp_path)  # fmt: skip
    args = [*TINY, "--evaluation-cycles", "50", "--test-cycles", "100", "--workers", "2", *growth]
    out, err = script("neat_vs_growth", args, tmp_path)
    doc = json.loads((tmp_path / "out" / "neat_vs_growth.json").read_text())
    assert doc["sweep"] == {"ran": 0, "skipped": 2}  # table1.py's runs of the same config
    assert doc["neat_runs"] == {"ran": 2, "reused": 0}
    assert doc["window"] == 50 and doc["config"]["physics"] == "kinematic"
    for method in ("growth", "neat"):
        runs = doc[method]["runs"]
        assert [r["seed"] for r in runs] == [0, 1]
        assert [r["tests"]["validation_world"]["world"] for r in runs] == ["gen:1000", "gen:1001"]
        assert all(r["tests"]["broken_sonar"]["faults"] == [1] for r in runs)
        assert all(r["tests"]["broken_sonar"]["world"] == "office" for r in runs)
        assert doc["summary"][method]["final_reward"]["of"] == 2
        assert set(runs[0]["first_reaching"]) == {"0.2", "0.3"}
    assert [r["robot_cycles"] for r in doc["growth"]["runs"]] == [300, 300]
    assert [r["robot_cycles"] for r in doc["neat"]["runs"]] == [2 * 4 * 50] * 2
    md = (tmp_path / "out" / "neat_vs_growth.md").read_text()
    assert "| robot-cycles to a smoothed reward of 0.3: median |" in md
    assert "| frozen, training world, sonar 1 dead: crashes per 1000 cycles |" in md
    assert md in out and (tmp_path / "out" / "neat_vs_growth.png").stat().st_size > 0
    assert "2 runs of 300 cycles (0 to run, 2 reused" in err


@pytest.mark.parametrize("name", ["neat_baseline", "neat_vs_growth"])
def test_without_neat_python_the_scripts_say_how_to_install_it(tmp_path, name):
    import subprocess
    import sys

    from scriptkit import REPO

    code = (
        "import runpy, sys; sys.modules['neat'] = None; "  # import neat fails as if missing
        f"runpy.run_path({str(REPO / 'reproduce' / f'{name}.py')!r}, run_name='__main__')"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=environ(),
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 2
    hint = 'pip install -c constraints.txt -e ".[neat]"'
    assert proc.stderr == f"{name}.py: error: neat-python is not installed; {hint}\n"
