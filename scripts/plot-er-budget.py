#!/usr/bin/env python3
"""The buffer sweep figure of docs/experiments/controls.md: `er`'s forgetting and ACC
against the frames its buffer keeps (development protocol, mean ± std over seeds), with
`finetune` (no buffer) as the reference. Reads the run directories' continual_metrics.csv.

    python3 scripts/plot-er-budget.py OUT.png RUN_1X RUN_SWEEP

RUN_1X holds `er/lr-1e-3` (1 × BioSLAM's bytes) and `finetune/default`
(protocols/dev/campus-er.toml); RUN_SWEEP holds `er/default` (¼) and `er/budget-4`
(protocols/dev/campus-er-budget.toml). Needs matplotlib.
"""
import csv
import statistics as st
import sys
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def metrics(run):
    out = defaultdict(list)
    for r in csv.DictReader(open(f"{run}/continual_metrics.csv")):
        out[(f"{r['method']}/{r['variant']}", r["split"], r["metric"])].append(float(r["value"]))
    return out


def main():
    out, one, sweep = sys.argv[1], metrics(sys.argv[2]), metrics(sys.argv[3])
    # (frames kept, metrics, cell): 170, 682, 2730 frames of 3 × 64 × 64.
    points = [(170, sweep, "er/default"), (682, one, "er/lr-1e-3"), (2730, sweep, "er/budget-4")]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    panels = [("forgetting", "forgetting (lower: retains)"), ("acc", "ACC (mean final WR)")]
    for ax, (metric, title) in zip(axes, panels):
        for split, colour in [("test", "#0072B2"), ("seen", "#E69F00")]:
            xs = [p[0] for p in points]
            ms = [st.mean(p[1][(p[2], split, metric)]) for p in points]
            sd = [st.stdev(p[1][(p[2], split, metric)]) for p in points]
            ax.errorbar(xs, ms, yerr=sd, marker="o", color=colour, capsize=3, label=f"er, {split}")
            ft = st.mean(one[("finetune/default", split, metric)])
            ax.axhline(ft, color=colour, linestyle="--", linewidth=1, label=f"finetune, {split}")
        ax.set_xscale("log")
        ax.minorticks_off()
        ax.set_xticks([170, 682, 2730])
        ax.set_xticklabels(["170\n(¼)", "682\n(1×)", "2730\n(4×)"])
        ax.set_xlabel("frames kept (× BioSLAM's memory bytes)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[1].legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8)
    fig.suptitle("er's buffer sweep, development protocol, 3 seeds (synthetic)")
    fig.tight_layout()
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main()
