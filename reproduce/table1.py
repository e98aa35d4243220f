"""Table 1 of the paper: N runs of the growing controller, their performance and topology.

    python reproduce/table1.py                      # the paper's protocol: 50 runs x 20000 cycles
    python reproduce/table1.py --runs 4 --cycles 3000 --workers 2 --out tmp
    python reproduce/table1.py --map ../shared/maps/AMROffice.map

Runs seeds SEED..SEED+RUNS-1 in parallel (resuming: finished runs under OUT/runs are reused),
plus a few baseline runs (random, Braitenberg, the hand-wired network) for scale; prints our
min/max/avg beside the paper's and writes OUT/table1.json, OUT/table1.md, OUT/table1.csv and
OUT/table1.png (the nine rows against the paper's bands).
Tracked in MLflow (experiment "table1") unless --no-mlflow. See docs/reproduce.md.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from reproduce import cli, paper
from reproduce.config import REWARDS, ExperimentConfig
from reproduce.experiment import Plan, Report, reuse_line, run_script
from reproduce.parallel import Sweep
from reproduce.plots import plot_table1
from reproduce.runner import TABLE1_ROWS, RunResult, seed_independent, table1_row
from reproduce.store import Job

BASELINES = ("random", "braitenberg", "handwired")
EXTRA_ROWS = ("inhibitory_axons_local", "inhibitory_axons_learned", "hidden_neurons", "layers")


@dataclass(frozen=True)
class Args(cli.CommonArgs):
    """Flags of this script; defaults are the paper's protocol (plus the common flags)."""

    runs: int = cli.flag(paper.TABLE1_RUNS, "runs (seeds seed..seed+runs-1)", cli.positive_int)
    cycles: int = cli.flag(paper.TABLE1_CYCLES, "control cycles per run", cli.positive_int)
    baseline_runs: int = cli.flag(
        5,
        "runs of each baseline (random, braitenberg, handwired; the last two give the same run "
        "for every seed in a noise-free world, so they run once)",
        cli.non_negative_int,
    )
    reward: str = cli.flag("run3", "reward variant (Table 1: the final one)", choices=REWARDS)


# ---------------------------------------------------------------------- table building
def summarise(results: Sequence[RunResult], keys: Sequence[str]) -> dict[str, dict[str, Any]]:
    """min/max/avg over runs of each key (None where the runs have no value)."""
    out = {}
    for key in keys:
        values = [_value(r, key) for r in results]
        values = [v for v in values if v is not None]
        if values:
            out[key] = {"min": min(values), "max": max(values), "avg": sum(values) / len(values)}
        else:
            out[key] = {"min": None, "max": None, "avg": None}
    return out


def _value(result: RunResult, key: str) -> float | None:
    t = result.table1
    v = t[key] if key in t else t["extra"].get(key)
    return None if v is None else float(v)


def growth_summary(results: Sequence[RunResult]) -> dict[str, Any]:
    """How much the networks grew: the mean hidden neurons per network, and how many runs
    (and what share) ended with at least one learned inhibitory axon."""
    n = len(results)
    extra = [r.table1["extra"] for r in results]
    learned = sum(e["inhibitory_axons_learned"] > 0 for e in extra)
    return {
        "runs": n,
        "hidden_neurons_mean": sum(e["hidden_neurons"] for e in extra) / n,
        "learned_inhibition_runs": learned,
        "learned_inhibition_fraction": learned / n,
    }


def learning_summary(results: Sequence[RunResult]) -> dict[str, Any]:
    n = len(results)
    improved = sum(bool(r.table1["extra"]["reward_improved"]) for r in results)
    fell = sum(bool(r.table1["extra"]["crashes_fell"]) for r in results)
    return {
        "runs": n,
        "reward_improved": improved,
        "crash_rate_fell": fell,
        "reward_improved_fraction": improved / n,
        "crash_rate_fell_fraction": fell / n,
    }


def in_range(rows: dict[str, dict[str, Any]]) -> dict[str, bool | None]:
    out: dict[str, bool | None] = {}
    for key, (lo, hi, _avg) in paper.TABLE1.items():
        avg = rows[key]["avg"]
        out[key] = None if avg is None else bool(lo <= avg <= hi)
    return out


def summary_metrics(doc: dict[str, Any]) -> dict[str, float | None]:
    """The parent run's metrics: the nine rows' averages (``total_reward.avg`` ...), how many
    lie in the paper's min–max (``rows_in_paper_range``), and the learning counts
    (``learning.*``). Min and max of each row are in ``table1.json``."""
    out: dict[str, float | None] = {f"{k}.avg": row["avg"] for k, row in doc["rows"].items()}
    out["rows_in_paper_range"] = sum(ok is True for ok in doc["in_paper_range"].values())
    return out | {f"learning.{k}": v for k, v in doc["learning"].items()}


def _f(v: Any) -> str:
    if v is None:
        return "—"
    return f"{v:.2f}"


def _raw(v: Any) -> str:
    return "" if v is None else repr(float(v))


def table_lines(doc: dict[str, Any], fmt: Any = _f) -> list[list[str]]:
    """Header + one line per row: ours, the paper's, in range, baseline averages."""
    header = [
        "row",
        "ours_min",
        "ours_max",
        "ours_avg",
        "paper_min",
        "paper_max",
        "paper_avg",
        "avg_in_paper_range",
    ]
    header += [f"{b}_avg" for b in doc["baselines"]]
    lines = [header]
    for key in TABLE1_ROWS:
        ours = doc["rows"][key]
        lo, hi, avg = paper.TABLE1[key]
        ok = doc["in_paper_range"][key]
        line = [key, fmt(ours["min"]), fmt(ours["max"]), fmt(ours["avg"])]
        line += [fmt(lo), fmt(hi), fmt(avg), "" if ok is None else ("yes" if ok else "NO")]
        line += [fmt(b["rows"][key]["avg"]) for b in doc["baselines"].values()]
        lines.append(line)
    return lines


def render_text(doc: dict[str, Any]) -> str:
    lines = table_lines(doc)
    widths = [max(len(line[i]) for line in lines) for i in range(len(lines[0]))]
    text = []
    for line in lines:
        pairs = enumerate(zip(line, widths, strict=True))
        cells = [c.rjust(w) if i else c.ljust(w) for i, (c, w) in pairs]
        text.append("  ".join(cells))
    return "\n".join(text)


def rows_markdown(doc: dict[str, Any]) -> list[str]:
    """The nine rows as a markdown table (:func:`table_lines`, the paper's row labels)."""
    lines = table_lines(doc)
    labels = ["Table 1 row"] + [paper.TABLE1_LABELS[k] for k in TABLE1_ROWS]
    out = ["| " + " | ".join([labels[0]] + lines[0][1:]) + " |"]
    out.append("|" + "---|" * len(lines[0]))
    for label, line in zip(labels[1:], lines[1:], strict=True):
        out.append("| " + " | ".join([label] + line[1:]) + " |")
    return out


def render_markdown(doc: dict[str, Any]) -> str:
    out = rows_markdown(doc)
    extra = doc["extra_rows"]
    learn = doc["learning"]
    out += [
        "",
        f"{learn['runs']} runs x {doc['config']['cycles']} cycles, seeds "
        f"{doc['seeds'][0]}..{doc['seeds'][-1]}. Paper: {paper.SOURCE}.",
        f"Inhibitory axons split: local avg {_f(extra['inhibitory_axons_local']['avg'])}, "
        f"learned avg {_f(extra['inhibitory_axons_learned']['avg'])}.",
        f"Learning: reward of the last quarter above the first in {learn['reward_improved']}"
        f"/{learn['runs']} runs; crashes per 1000 cycles fell in {learn['crash_rate_fell']}"
        f"/{learn['runs']} runs.",
    ]
    return "\n".join(out) + "\n"


def render_csv(doc: dict[str, Any]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(table_lines(doc, _raw))
    return buf.getvalue()


def build_doc(
    config: ExperimentConfig,
    results: Sequence[RunResult],
    baselines: dict[str, tuple[ExperimentConfig, Sequence[RunResult]]],
) -> dict[str, Any]:
    rows = summarise(results, TABLE1_ROWS)
    return {
        "rows": rows,
        "runs": [table1_row(r) for r in results],
        "config": config.to_dict(),
        "config_hash": config.config_hash(),
        "seeds": [r.seed for r in results],
        "paper": {k: dict(min=v[0], max=v[1], avg=v[2]) for k, v in paper.TABLE1.items()},
        "paper_source": paper.SOURCE,
        "in_paper_range": in_range(rows),
        "extra_rows": summarise(results, EXTRA_ROWS),
        "learning": learning_summary(results),
        "baselines": {
            name: {
                "rows": summarise(runs, TABLE1_ROWS),
                "runs": [table1_row(r) for r in runs],
                "config_hash": bconf.config_hash(),
            }
            for name, (bconf, runs) in baselines.items()
        },
    }


# ---------------------------------------------------------------------- main
def table1_jobs(
    config: ExperimentConfig, runs: int, baseline_runs: int, seed: int = 0
) -> list[Job]:
    """Table 1's runs: ``runs`` of ``config`` (seeds seed..seed+runs-1), then each baseline's
    ``baseline_runs`` (:data:`BASELINES`, ``config`` with that controller); a baseline that
    gives the same run for every seed (``runner.seed_independent``) runs once."""
    base_seeds = cli.seeds(seed, baseline_runs)
    jobs = [(config, s) for s in cli.seeds(seed, runs)]
    for b in BASELINES:
        bc = config.replace(controller=b)
        jobs += [(bc, s) for s in (base_seeds[:1] if seed_independent(bc) else base_seeds)]
    return jobs


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser, args = cli.parse_args(Args, argv, "table1.py", __doc__)
    config = cli.experiment_config(parser, args, controller="growsnn")
    baseline_configs = {b: config.replace(controller=b) for b in BASELINES}
    jobs = table1_jobs(config, args.runs, args.baseline_runs, args.seed)
    plan = Plan(
        "table1",
        "Table 1",
        f"table1-{args.runs}x{args.cycles}",
        base=config,
        jobs=jobs,
        params=cli.args_dict(args),
        tags_of=lambda r: {"variant": r.config.controller},
        label_of=lambda c: c.controller if c == config else f"{c.controller} (baseline)",
    )

    def build(sweep: Sweep) -> Report:
        results = [r for r in sweep.results if r.config == config]
        baselines = {
            b: (bc, [r for r in sweep.results if r.config == bc])
            for b, bc in baseline_configs.items()
            if args.baseline_runs
        }
        doc = build_doc(config, results, baselines)
        md, csv_ = args.out / "table1.md", args.out / "table1.csv"
        texts = {md: render_markdown(doc), csv_: render_csv(doc)}
        json_, png = args.out / "table1.json", args.out / "table1.png"
        plot_table1(doc["rows"], doc["runs"], png)
        return Report(summary_metrics(doc), doc, json_, texts, artifacts=[json_, md, csv_, png])

    done = run_script(plan, args, build)
    sweep, doc = done.sweep, done.report.doc
    assert doc is not None
    paths = done.report.artifacts

    print(f"Table 1: {args.runs} runs x {args.cycles} cycles")
    print(reuse_line(sweep, args.out))
    print(render_text(doc))
    learn = doc["learning"]
    print(
        f"learning: reward improved in {learn['reward_improved']}/{learn['runs']} runs, "
        f"crash rate fell in {learn['crash_rate_fell']}/{learn['runs']}; inhibitory axons "
        f"local avg {_f(doc['extra_rows']['inhibitory_axons_local']['avg'])}, learned avg "
        f"{_f(doc['extra_rows']['inhibitory_axons_learned']['avg'])}"
    )
    print(f"wrote {', '.join(str(p) for p in paths)}")
    return doc


if __name__ == "__main__":
    main()
