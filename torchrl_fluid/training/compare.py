"""Finished runs side by side: each run folder's ``results.json`` as rows of one comparison.

A training recipe ends by writing ``results.json`` into its run folder (the
final protocol for the trained controller, optionally the scripted baseline
and transfer settings); ``recipes/evaluate.py`` writes a list of the same
summaries. :func:`comparison_rows` reads either kind into rows, with the
training budget beside each trained method's score; the tables and the
paired comparison of those rows are :func:`torchrl_fluid.evaluation.results_markdown`
and :func:`torchrl_fluid.evaluation.paired_rows`.
"""
from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path


def load_results(run_dir: str | Path) -> dict:
    """A run folder's ``results.json`` as ``{"results": [...], "frames": ..., "train_hours": ...}``."""
    path = Path(run_dir) / "results.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: the run has not finished its final evaluation")
    data = json.loads(path.read_text())
    if isinstance(data, list):  # recipes/evaluate.py: only the summaries
        data = {"results": data}
    if not isinstance(data, dict) or not isinstance(data.get("results"), list):
        raise ValueError(f"{path} holds no list of results")
    return data


def comparison_rows(runs: Mapping[str, str | Path]) -> list[dict]:
    """One row per evaluated method over ``{label: run folder}``, in the given order.

    A training run's own result (its first) takes the run's label; its other
    rows (the scripted baseline, transfer settings) keep theirs. A label seen
    twice, e.g. the scripted baseline evaluated by two runs, is kept once.
    """
    rows, seen = [], set()
    for label, run_dir in runs.items():
        data = load_results(run_dir)
        for i, res in enumerate(data["results"]):
            trained_here = i == 0 and "frames" in data
            name = label if trained_here else res.get("label", "?")
            if not trained_here and name in seen:
                continue
            seen.add(name)
            rows.append({**res, "label": name,
                         "frames": data.get("frames") if trained_here else None,
                         "train_hours": data.get("train_hours") if trained_here else None})
    return rows
