"""Run tracking: wandb (offline by default) beside a CSV log that is always written.

:class:`RunLogger` composes TorchRL's loggers: a :class:`~torchrl.record.loggers.CSVLogger`
(one ``scalars/<name>.csv`` per metric, the fallback and the source of the
curve plots) and, when asked, a :class:`~torchrl.record.loggers.WandbLogger`
(``mode="offline"`` writes a run folder you can ``wandb sync`` later;
``"online"`` streams it). A wandb run that cannot start (no package, no
network in online mode) falls back to CSV with a warning instead of
stopping the training. The wandb run id is kept so a resumed run appends to
the same run.

Metric names are stable, ``<section>/<name>``: ``train/...`` (losses, alpha,
episode return), ``eval/...`` (the benchmark's metric), ``time/...``.
"""
from __future__ import annotations

import csv
import logging
import uuid
import warnings
from pathlib import Path

from torchrl.record.loggers import CSVLogger

log = logging.getLogger("torchrl_fluid.training")

BACKENDS = ("wandb", "csv")
WANDB_MODES = ("offline", "online", "disabled")


class RunLogger:
    """Scalars to CSV (always) and wandb (optional); videos as files, also sent to wandb.

    Args:
        run_dir: the run's folder (CSV under ``run_dir/csv``, wandb under ``run_dir/wandb``).
        exp_name: the experiment name (wandb run name).
        backend: ``"wandb"`` or ``"csv"``.
        mode: wandb mode, ``"offline"`` (default), ``"online"`` or ``"disabled"``.
        project: wandb project.
        run_id: resume this wandb run (a resumed training passes the id it saved).
        config: the run's config, stored with the wandb run.
    """

    def __init__(self, run_dir, exp_name: str, backend: str = "wandb", mode: str = "offline",
                 project: str = "torchrl_fluid", run_id: str | None = None, config: dict | None = None):
        if backend not in BACKENDS:
            raise ValueError(f"logger backend must be one of {BACKENDS}; got {backend!r}")
        if mode not in WANDB_MODES:
            raise ValueError(f"wandb mode must be one of {WANDB_MODES}; got {mode!r}")
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.exp_name = exp_name
        self.csv = CSVLogger(exp_name="csv", log_dir=str(self.run_dir))
        self.run_id = run_id or uuid.uuid4().hex[:12]
        self.wandb = None
        if backend == "wandb" and mode != "disabled":
            self.wandb = self._start_wandb(mode, project, config)

    def _start_wandb(self, mode, project, config):
        try:
            from torchrl.record.loggers import WandbLogger

            save_dir = self.run_dir / "wandb"
            save_dir.mkdir(exist_ok=True)
            return WandbLogger(exp_name=self.exp_name, offline=(mode == "offline"), save_dir=str(save_dir),
                               id=self.run_id, project=project, config=config, resume="allow",
                               log_env_packages=False, settings={"silent": True, "console": "off"})
        except Exception as exc:  # no wandb, no network, bad credentials: keep training, log to CSV
            warnings.warn(f"wandb could not start ({exc}); logging to CSV only under {self.run_dir / 'csv'}",
                          stacklevel=2)
            return None

    @property
    def csv_dir(self) -> Path:
        return scalars_dir(self.run_dir)

    def log_scalars(self, metrics: dict, step: int) -> None:
        """Log each ``name: value`` at ``step`` (frames collected so far)."""
        for name, value in metrics.items():
            self.csv.log_scalar(name, float(value), step=step)
        if self.wandb is not None:
            self.wandb.experiment.log({k: float(v) for k, v in metrics.items()}, step=step)

    def log_video_file(self, name: str, path, step: int) -> None:
        """Attach a written MP4/GIF to the wandb run (the file itself stays in the run folder)."""
        if self.wandb is None:
            return
        try:
            import wandb

            self.wandb.experiment.log({name: wandb.Video(str(path), format=Path(path).suffix[1:])}, step=step)
        except Exception as exc:  # video encoding extras missing: the file is still on disk
            log.warning("could not attach %s to wandb: %s", path, exc)

    def read_scalars(self, name: str) -> list[tuple[int, float]]:
        """(step, value) rows of one metric from the CSV log."""
        return read_scalars(self.run_dir, name)

    def finish(self) -> None:
        if self.wandb is not None:
            self.wandb.experiment.finish()
            self.wandb = None


def scalars_dir(run_dir) -> Path:
    """Where a run folder's CSV log keeps one ``<name>.csv`` per metric (TorchRL's CSVLogger layout)."""
    return Path(run_dir) / "csv" / "scalars"


def read_scalars(run_dir, name: str) -> list[tuple[int, float]]:
    """(step, value) rows of metric ``name`` from a run folder's CSV log (empty if never logged)."""
    path = scalars_dir(run_dir) / f"{name}.csv"
    if not path.is_file():
        return []
    with open(path) as fh:
        return [(int(float(r[0])), float(r[1])) for r in csv.reader(fh) if len(r) >= 2]
