"""Training curves from a run's ``log.csv``: return and the paper's three quantities."""

from __future__ import annotations

import csv
import math
from pathlib import Path


def _column(rows: list[dict], key: str) -> list[float]:
    out = []
    for r in rows:
        try:
            out.append(float(r.get(key, "nan") or "nan"))
        except ValueError:
            out.append(math.nan)
    return out


def plot_training(csv_path: str | Path, png_path: str | Path) -> None:
    """Six panels over environment steps: return, objective / rule (train and validation),
    mean task completion time, penalty P, mean tardiness H, makespan."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    with open(csv_path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    steps = _column(rows, "global_step")
    panels = [("episode/return", "episode return"),
              ("episode/rel_objective", "objective / rule objective"),
              ("episode/mean_completion", "mean task completion time"),
              ("episode/penalty", "penalty degree P"),
              ("episode/mean_tardiness", "mean tardiness H"),
              ("episode/makespan", "makespan")]
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5))
    for ax, (key, title) in zip(axes.ravel(), panels):
        ax.plot(steps, _column(rows, key), lw=1.2, label="training episodes")
        if key == "episode/rel_objective":
            val = _column(rows, "val/ratio_to_rule")
            pts = [(s, v) for s, v in zip(steps, val) if not math.isnan(v)]
            if pts:
                ax.plot(*zip(*pts), "o-", ms=3, label="validation (greedy, mean obj / mean rule)")
            ax.axhline(1.0, color="grey", lw=0.8, ls="--")
            ax.legend(fontsize=7)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("environment steps", fontsize=8)
        ax.tick_params(labelsize=8)
        ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda x, _: f"{x / 1000:g}k"))
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)
