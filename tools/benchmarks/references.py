#!/usr/bin/env python3
"""The georgesung/TD3 reference column of the suite's tables, recomputed from that repository's curves.

    python tools/benchmarks/references.py LEARNING_CURVES > results/measurements/references_georgesung.txt

LEARNING_CURVES is its learning_curves/ folder (github.com/georgesung/TD3): TD3_<env>_<seed>.npy, seeds
0-9. It prints, per env, the mean +- sample std over seeds of the final evaluation, of the mean of the last
10, and of both near 5e5, each beside the figure plot_results.REFERENCES quotes.
"""

import os
import sys

import numpy as np

# tools/, for plot_results (and the records and sweep it imports)
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import plot_results  # noqa: E402


def print_references(folder: str) -> int:
    """The georgesung/TD3 column from its curves (TD3_<env>_<seed>.npy, seeds 0-9: an evaluation at step 0,
    one at the first episode end after every 5e3 steps, one at the end): mean +- sample std over seeds of the
    final evaluation, of the one near 5e5, and of the mean of the last 10 up to each, beside REFERENCES'."""
    print(
        f"env | seeds | final: mean +- std (quoted) | last {plot_results.LAST}: mean +- std (quoted) | near 5e5: mean +- std"
        f" (quoted) | last {plot_results.LAST} to 5e5: mean +- std (quoted) | lowest final (seed)"
    )
    for env in plot_results.SUITE_ORDER:
        paths = [os.path.join(folder, f"TD3_{env}_{seed}.npy") for seed in range(10)]
        if not all(os.path.exists(p) for p in paths):
            sys.stderr.write(f"references.py: error: {folder} lacks TD3_{env}_<0-9>.npy\n")
            return 2
        curves = [np.load(p) for p in paths]
        cells = []
        for budget, index in ((1_000_000, len(curves[0]) - 1), (500_000, 500_000 // 5000)):
            at = [c[index] for c in curves]
            last = [
                c[index + 1 - plot_results.LAST : index + 1].mean() for c in curves
            ]  # the last 10 up to that one
            for key, values in (("fujimoto", at), ("fujimoto_last10", last)):
                v = np.array(values)
                cells.append(
                    f"{v.mean():.0f} +- {v.std(ddof=1):.0f} ({plot_results.fmt_ref(plot_results.REFERENCES[env][key][budget])})"
                )
        finals = [c[-1] for c in curves]
        low = int(np.argmin(finals))
        print(f"{env} | {len(curves)} | {' | '.join(cells)} | {finals[low]:.1f} ({low})")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        sys.stderr.write("references.py: error: give its learning_curves/ folder, and nothing else\n")
        return 2
    return print_references(argv[0])


if __name__ == "__main__":
    sys.exit(main())
