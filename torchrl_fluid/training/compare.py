"""Tables across finished runs: the paper's Table 6/7 form from each run's ``results.json``.

A training recipe ends by writing ``results.json`` into its run folder (the
final protocol for the trained controller, optionally the scripted baseline
and transfer settings); ``recipes/evaluate.py`` writes a list of the same
summaries. :func:`comparison_rows` reads either kind, :func:`results_markdown`
lays them out one row per method, with the training budget beside the score
so runs of unequal length are not compared unawares. :func:`paired_rows` pairs
each method with a baseline evaluated on the same simulators.
"""
from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

from ..envs.evaluation import EvaluationResult, can_pair, paired_difference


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


def results_markdown(rows: list[dict]) -> str:
    """The rows of :func:`comparison_rows` as a Markdown table."""
    lines = ["| method | metric | mean | std over simulators | stderr | simulators x trials | frames | train hours |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        frames = f"{r['frames']:,}" if r.get("frames") is not None else "-"
        hours = f"{r['train_hours']:.2f}" if r.get("train_hours") is not None else "-"
        lines.append(f"| {r['label']} | {r['metric']} | {r['mean']:.3f} | {r['std_over_simulators']:.3f} | "
                     f"{r.get('stderr', float('nan')):.3f} | {r['num_simulators']} x {r['trials']} | {frames} | {hours} |")
    return "\n".join(lines)


def paired_rows(rows: list[dict], against: str = "scripted") -> list[dict]:
    """Each row of :func:`comparison_rows` minus the ``against`` row met on the same simulators.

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
