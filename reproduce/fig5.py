"""Figure 5 of the paper: the three reward variants, over several seeds.

    python reproduce/fig5.py                     # 3 variants x 5 seeds x 20000 cycles
    python reproduce/fig5.py --seeds 3 --cycles 5000 --workers 2 --out tmp

Run 1 rewards forward movement only (the paper: the robot learns to hold its position); Run 2
adds the "activity reward"; Run 3 (the paper's final reward) also punishes no or only small
forward movement (the paper: the highest and most stable reward). Each curve is the smoothed
reward, mean over seeds with a 95% band; the late reward of Run 3 and Run 1 is compared with
Welch's t-test. Writes OUT/fig5.png and OUT/fig5.json; tracked in MLflow (experiment "fig5")
unless --no-mlflow. See docs/reproduce.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from reproduce import cli
from reproduce.config import REWARDS, ExperimentConfig
from reproduce.figures import run_figure

#: Curve label -> reward variant: "Run 1 (run1)", "Run 2 (run2)", "Run 3 (run3)".
VARIANTS = {f"Run {r[-1]} ({r})": r for r in REWARDS}
#: The variants whose late rewards are tested: the paper's final reward against the first.
TEST_PAIR = ("Run 3 (run3)", "Run 1 (run1)")


def variants(config: ExperimentConfig) -> dict[str, ExperimentConfig]:
    """The figure's curves, by label: ``config`` under each reward variant."""
    return {label: config.replace(reward=r) for label, r in VARIANTS.items()}


@dataclass(frozen=True)
class Args(cli.CommonArgs):
    """Flags of this script (plus the common flags)."""

    seeds: int = cli.flag(5, "seeds per curve, the same for every variant", cli.positive_int)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser, args = cli.parse_args(Args, argv, "fig5.py", __doc__)
    config = cli.experiment_config(parser, args, controller="growsnn")
    if any(s.split("=")[0].strip() == "reward" for s in args.set):
        parser.fail("--set reward=...: fig5.py runs all three reward variants itself")
    return run_figure(
        name="fig5",
        paper_ref="Fig. 5",
        title="Fig. 5: reward variants (smoothed reward, mean over seeds, 95% band)",
        variants=variants(config),
        test_pair=TEST_PAIR,
        args=args,
        metric_keys=VARIANTS,  # late_reward.run1.mean ...
    )


if __name__ == "__main__":
    main()
