"""The one writer of a run folder's ``results.md`` and ``results.json`` (training and evaluation recipes alike).

``results.json`` (schema version 1), what ``recipes/compare.py`` and
:func:`torchrl_fluid.training.comparison_rows` read:

.. code-block:: text

    {
      "schema": 1,
      "kind": "training" | "evaluation",   # recipes/train.py | recipes/evaluate.py
      "run_dir": "<the run folder>",
      "results": [                         # one per evaluated method (and setting), in order
        {"label", "metric", "mean", "std_over_simulators", "stderr", "num_simulators", "trials",
         "values": [[per-episode metric, one row per simulator]], "simulators": [{drawn parameters}]}
      ],
      "paired": [                          # each method against the baseline on the same simulators
        {"a", "b", "metric", "mean_difference", "stderr", "simulators_above", "simulators_below",
         "simulators_level", "episodes_a", "episodes_b"}
      ],
      # kind "training" only (the first result is then the trained controller's):
      "iterations", "frames", "train_hours",
      "selected_iteration",                # the evaluated controller's iteration (train.keep_best)
      "best_check"                         # its check on the validation simulators (null: none kept)
    }

``results.md`` shows the same: the comparison table, the paired table, then
each result's per-simulator table. Both are written atomically.
"""
from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from ..evaluation import EvaluationResult, comparison_table, paired_rows, paired_table, without_episodes
from ..utils.atomic import write_text_atomic

SCHEMA_VERSION = 1


@dataclass(frozen=True)
class TrainingRun:
    """What a training run adds to its results: its length and which controller was evaluated."""

    iterations: int
    frames: int
    train_hours: float
    selected_iteration: int
    best_check: float | None = None


def results_summary(run_dir: str | Path, results: Sequence[EvaluationResult], training: TrainingRun | None = None,
                    baseline: str = "scripted") -> dict:
    """The ``results.json`` content (schema above); each result is paired with the ``baseline`` on its simulators."""
    if not results:
        raise ValueError("results_summary needs at least one evaluation result")
    rows = [r.summary() for r in results]
    summary = {"schema": SCHEMA_VERSION, "kind": "training" if training is not None else "evaluation",
               "run_dir": str(run_dir), "results": rows, "paired": paired_rows(rows, against=baseline)}
    if training is not None:
        summary.update(asdict(training))
    return summary


def write_results(run_dir: str | Path, results: Sequence[EvaluationResult], training: TrainingRun | None = None,
                  baseline: str = "scripted") -> dict:
    """Write ``results.md`` and ``results.json`` into ``run_dir``; returns the JSON content."""
    run_dir = Path(run_dir)
    summary = results_summary(run_dir, results, training, baseline)
    text = [comparison_table(list(results)), ""]
    if summary["paired"]:
        text += [paired_table(summary["paired"]), ""]
    for r in results:
        text += [f"### {r.label}", "", r.table(), ""]
    write_text_atomic(run_dir / "results.md", "\n".join(text))
    write_text_atomic(run_dir / "results.json", json.dumps(summary, indent=2))
    return summary


def printable(summary: dict) -> dict:
    """``summary`` without the per-episode values and simulators (the one-line JSON a recipe prints)."""
    return {**summary, "results": [without_episodes(r) for r in summary["results"]]}

