"""Small output helpers shared by the nbt-bench commands: CSV tables, saved figures,
moving means of learning curves."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


def write_csv(path: str | Path, rows: list[dict], fieldnames=None) -> None:
    """Write ``rows`` (dicts) as a CSV with a header: ``fieldnames`` or the first row's keys."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(fieldnames if fieldnames is not None else rows[0]))
        w.writeheader()
        w.writerows(rows)


def save_figure(fig, path: str | Path, dpi: int = 100) -> None:
    """Lay out, save and close a matplotlib figure."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def moving_mean(t: np.ndarray, v: np.ndarray, parts: int) -> tuple[np.ndarray, np.ndarray]:
    """The moving mean of ``v`` over 1/``parts`` of its length, with the matching ``t``."""
    n = max(1, len(v) // parts)
    return t[n - 1:], np.convolve(v, np.ones(n) / n, mode="valid")
