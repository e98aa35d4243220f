"""Figure 6 of the paper: local inhibition off vs on, over several seeds.

    python reproduce/fig6.py                     # 2 variants x 5 seeds x 20000 cycles
    python reproduce/fig6.py --seeds 3 --cycles 5000 --workers 2 --out tmp

The paper: without local inhibition no phase of significant positive reward; with it the
reward is clearly higher. Variants: ``network.local_inhibition`` false (Run 1) and true
(Run 2), everything else equal. Each curve is the smoothed reward, mean over seeds with a 95%
band; the late reward of the two is compared with Welch's t-test. Writes OUT/fig6.png and
OUT/fig6.json; tracked in MLflow (experiment "fig6") unless --no-mlflow. See
docs/reproduce.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from reproduce import cli
from reproduce.config import REWARDS, ExperimentConfig
from reproduce.figures import run_figure

OFF, ON = "Run 1: no local inhibition", "Run 2: local inhibition"
#: The variants whose late rewards are tested: with local inhibition against without.
TEST_PAIR = (ON, OFF)


def variants(config: ExperimentConfig) -> dict[str, ExperimentConfig]:
    """The figure's curves, by label: ``config`` without and with local inhibition."""
    return {
        OFF: config.with_overrides(["network.local_inhibition=false"]),
        ON: config.with_overrides(["network.local_inhibition=true"]),
    }


@dataclass(frozen=True)
class Args(cli.CommonArgs):
    """Flags of this script (plus the common flags)."""

    seeds: int = cli.flag(5, "seeds per curve, the same for every variant", cli.positive_int)
    reward: str = cli.flag("run3", "reward variant (the paper's final one)", choices=REWARDS)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser, args = cli.parse_args(Args, argv, "fig6.py", __doc__)
    config = cli.experiment_config(parser, args, controller="growsnn")
    if any(s.split("=")[0].strip() == "network.local_inhibition" for s in args.set):
        parser.fail("--set network.local_inhibition=...: fig6.py runs both settings itself")
    return run_figure(
        name="fig6",
        paper_ref="Fig. 6",
        title="Fig. 6: local inhibition (smoothed reward, mean over seeds, 95% band)",
        variants=variants(config),
        test_pair=TEST_PAIR,
        args=args,
        metric_keys={OFF: "inhibition_off", ON: "inhibition_on"},
    )


if __name__ == "__main__":
    main()
