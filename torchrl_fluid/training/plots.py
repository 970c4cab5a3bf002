"""Training curves as PNG, read back from runs' CSV logs (matplotlib, headless).

:func:`plot_curves` draws one run (the recipes call it at the end of training);
:func:`plot_runs` overlays several runs, one line each, as Figure 9 compares
the ablations.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .logger import read_scalars


def plot_curves(logger, names: list[str], path, title: str = "") -> Path | None:
    """One panel per metric in ``names`` (x: frames); returns the PNG path, or None if nothing was logged."""
    return plot_runs({"": logger.run_dir}, names, path, title)


def plot_runs(runs: Mapping[str, str | Path], names: list[str], path, title: str = "") -> Path | None:
    """One panel per metric in ``names``, one line per run (``{label: run folder}``).

    Panels with no logged value in any run are left out; returns None when no
    panel remains. The PNG is written through a temporary file, so a reader
    never sees half an image.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = {n: {label: read_scalars(run_dir, n) for label, run_dir in runs.items()} for n in names}
    series = {n: {label: rows for label, rows in per_run.items() if rows} for n, per_run in series.items()}
    series = {n: per_run for n, per_run in series.items() if per_run}
    if not series:
        return None
    fig, axes = plt.subplots(1, len(series), figsize=(4 * len(series), 3), squeeze=False)
    for ax, (name, per_run) in zip(axes[0], series.items()):
        for label, rows in per_run.items():
            steps, values = zip(*rows)
            ax.plot(steps, values, marker="o" if len(rows) < 30 else None, ms=3, lw=1.5, label=label or None)
        ax.set_title(name)
        ax.set_xlabel("frames")
        ax.grid(alpha=0.3)
        if any(per_run):
            ax.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(path)
    return path
