"""The protocol's scores and their statistics: per-simulator spread and the paired comparison.

An :class:`EvaluationResult` keeps every episode's metric (rows: simulators,
columns: trials) and the simulators they came from, so two methods evaluated
with the same protocol seed can later be compared simulator by simulator
(:func:`paired_difference`), also from their ``results.json`` summaries
(:func:`paired_rows`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from .tables import simulator_table

#: Differences within this of zero count as level.
LEVEL_TOLERANCE = 1e-9


@dataclass
class EvaluationResult:
    """Per-episode metrics of an evaluation (rows: simulators, columns: trials)."""

    metric_name: str
    values: torch.Tensor  # (num_simulators, trials)
    simulators: list[dict] = field(default_factory=list)
    label: str = ""
    #: the episode order it was run under (``protocol.PROTOCOLS``): "continual" or "episode"
    protocol: str = "continual"

    @property
    def mean(self) -> float:
        return float(self.values.mean())

    @property
    def std_over_simulators(self) -> float:
        per_sim = self.values.mean(1)
        return float(per_sim.std(unbiased=True)) if per_sim.numel() > 1 else 0.0

    @property
    def stderr(self) -> float:
        n = self.values.shape[0]
        return self.std_over_simulators / math.sqrt(n) if n > 1 else 0.0

    def summary(self) -> dict:
        """The JSON form: the statistics, and the per-episode values and simulators they came from
        (so a later comparison can pair two methods' scores simulator by simulator)."""
        return {"label": self.label, "metric": self.metric_name, "mean": round(self.mean, 4),
                "std_over_simulators": round(self.std_over_simulators, 4), "stderr": round(self.stderr, 4),
                "num_simulators": int(self.values.shape[0]), "trials": int(self.values.shape[1]),
                "protocol": self.protocol,
                "values": [[round(float(v), 4) for v in row] for row in self.values.tolist()],
                "simulators": self.simulators}

    @classmethod
    def from_summary(cls, summary: dict) -> "EvaluationResult":
        """Back from :meth:`summary` (a ``results.json`` entry); it must hold the per-episode ``values``."""
        if "values" not in summary:
            raise ValueError(f"the result {summary.get('label', '?')!r} has no per-episode 'values' (written "
                             "before they were kept); rerun its evaluation to pair it with another")
        # results written before the protocol was named were run with every episode from a fresh context
        return cls(summary["metric"], torch.tensor(summary["values"], dtype=torch.float32),
                   list(summary.get("simulators", [])), label=summary.get("label", ""),
                   protocol=summary.get("protocol", "episode"))

    def table(self) -> str:
        """A Markdown table: one row per simulator, then the mean +- spread (:func:`simulator_table`)."""
        return simulator_table(self)


def without_episodes(summary: dict) -> dict:
    """A :meth:`EvaluationResult.summary` without its per-episode values and simulators (for printing)."""
    return {k: v for k, v in summary.items() if k not in ("values", "simulators")}


def _unpairable(a: EvaluationResult, b: EvaluationResult) -> str:
    """Why ``a`` and ``b`` cannot be paired simulator by simulator ('' when they can)."""
    if a.metric_name != b.metric_name:
        return f"different metrics ({a.metric_name!r}, {b.metric_name!r})"
    if a.values.shape != b.values.shape:
        return (f"{tuple(a.values.shape)} against {tuple(b.values.shape)} simulators x trials; "
                "run both with the same protocol")
    if a.simulators != b.simulators:
        return "they were evaluated on different simulators (another protocol seed, distribution or setting)"
    if a.protocol != b.protocol and a.values.shape[1] > 1:  # with one trial the two orders are the same
        return f"they were run under different protocols ({a.protocol!r}, {b.protocol!r}): the trials' layouts differ"
    return ""


def can_pair(a: EvaluationResult, b: EvaluationResult) -> bool:
    """Whether :func:`paired_difference` applies: same metric, simulators and trials."""
    return not _unpairable(a, b)


def paired_difference(a: EvaluationResult, b: EvaluationResult) -> dict:
    """``a`` minus ``b`` on the same simulators, paired simulator by simulator.

    Two methods evaluated with the same protocol seed face the same unseen
    simulators, so the per-simulator difference removes the simulators' own
    spread (an easy simulator is easy for both). Returns the mean difference,
    its standard error over simulators, and on how many simulators ``a``
    scored above, below and level with ``b``.

    Raises:
        ValueError: when the two were not run on the same simulators and trials.
    """
    why = _unpairable(a, b)
    if why:
        raise ValueError(f"cannot pair {a.label!r} with {b.label!r}: {why}")
    diff = a.values.mean(1) - b.values.mean(1)
    n = diff.numel()
    stderr = float(diff.std(unbiased=True)) / math.sqrt(n) if n > 1 else 0.0
    return {"a": a.label, "b": b.label, "metric": a.metric_name, "mean_difference": round(float(diff.mean()), 4),
            "stderr": round(stderr, 4), "simulators_above": int((diff > LEVEL_TOLERANCE).sum()),
            "simulators_below": int((diff < -LEVEL_TOLERANCE).sum()),
            "simulators_level": int((diff.abs() <= LEVEL_TOLERANCE).sum()),
            "episodes_a": round(float(a.values.sum()), 4), "episodes_b": round(float(b.values.sum()), 4)}


def paired_rows(rows: list[dict], against: str = "scripted") -> list[dict]:
    """Each result row (a :meth:`EvaluationResult.summary`) minus the ``against`` row met on the same simulators.

    A row pairs with the first baseline row (label ``against``, or ``against [setting]``)
    whose simulators and trials are its own, so a transfer setting pairs with the
    baseline's run of that setting. Rows written without per-episode values, or
    with no such baseline, are left out.
    """
    base = [r for r in rows if r["label"] == against or r["label"].startswith(f"{against} [")]
    pairs = []
    for row in rows:
        if row in base or "values" not in row:
            continue
        a = EvaluationResult.from_summary(row)
        for b in (EvaluationResult.from_summary(b) for b in base if "values" in b):
            if can_pair(a, b):
                pairs.append(paired_difference(a, b))
                break
    return pairs
