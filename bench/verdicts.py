"""How often a verdict rule says "differs" when there is no effect, at a study's seed counts.

    .venv/bin/python bench/verdicts.py [--trials 4000] [--seeds 3,5,10]

Both procedures' seeds are drawn from one distribution (a Beta(2, 5), skewed like success
areas), so every "differs" is a false positive. Two rules: the reports' rule (the exact
permutation test at p <= 0.05, `salctl.reports.exact`) and the percentile bootstrap rule the
reports used before (a 95% interval that excludes 0). Prints each rule's rate per seed count.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from salctl.reports.exact import compare_seeds, percentile_rule  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=4000)
    ap.add_argument("--seeds", default="3,5,10")
    args = ap.parse_args(argv)
    print("| seeds per side | exact permutation, p <= 0.05 | percentile bootstrap excludes 0 |")
    print("|---|---|---|")
    for n in (int(s) for s in args.seeds.split(",")):
        rng = np.random.default_rng(n)
        ours = old = 0
        for _ in range(args.trials):
            t, c = rng.beta(2, 5, n), rng.beta(2, 5, n)
            ours += compare_seeds(t, c).side != 0
            old += percentile_rule(t, c, rng)
        print(f"| {n} | {ours / args.trials:.3f} | {old / args.trials:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
