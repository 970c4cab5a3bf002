"""Training curves as PNG, read back from the run's CSV log (matplotlib, headless)."""
from __future__ import annotations

from pathlib import Path


def plot_curves(logger, names: list[str], path, title: str = "") -> Path | None:
    """One panel per metric in ``names`` (x: frames); returns the PNG path, or None if nothing was logged."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = {n: logger.read_scalars(n) for n in names}
    series = {n: rows for n, rows in series.items() if rows}
    if not series:
        return None
    fig, axes = plt.subplots(1, len(series), figsize=(4 * len(series), 3), squeeze=False)
    for ax, (name, rows) in zip(axes[0], series.items()):
        steps, values = zip(*rows)
        ax.plot(steps, values, marker="o" if len(rows) < 30 else None, lw=1.5)
        ax.set_title(name)
        ax.set_xlabel("frames")
        ax.grid(alpha=0.3)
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
