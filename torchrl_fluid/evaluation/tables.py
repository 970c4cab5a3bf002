"""Markdown tables of evaluation results: per simulator, the paper's Table 6/7 form, paired rows.

Pure formatting: each function takes results (an
:class:`~torchrl_fluid.evaluation.EvaluationResult`, its ``summary()`` rows,
or :func:`~torchrl_fluid.evaluation.paired_difference` rows) and returns the
table's text.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .statistics import EvaluationResult

#: Simulator parameters shown as columns of :func:`simulator_table`, when the result records them.
SIMULATOR_COLUMNS = ("solver", "resolution", "gravity", "stiffness", "jet_speed", "density_ratio")


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    if isinstance(v, list):
        return "[" + ", ".join(f"{x:.2f}" for x in v) + "]"
    return str(v)


def simulator_table(result: "EvaluationResult") -> str:
    """One row per simulator (its parameters, each trial, the mean), then the mean +- spread."""
    values, sims = result.values, result.simulators
    keys = [k for k in SIMULATOR_COLUMNS if sims and k in sims[0]]
    head = "| sim | " + " | ".join(keys) + " | " + " | ".join(f"trial {t + 1}" for t in range(values.shape[1])) + " | mean |"
    lines = [head, "|" + "---|" * (len(keys) + values.shape[1] + 2)]
    for i, row in enumerate(values):
        info = sims[i] if i < len(sims) else {}
        cells = [_fmt(info.get(k)) for k in keys]
        lines.append(f"| {i} | " + " | ".join(cells) + " | " + " | ".join(f"{v:.2f}" for v in row.tolist()) + f" | {row.mean():.2f} |")
    lines.append(f"\n**{result.label or 'policy'}: {result.metric_name} = {result.mean:.3f} +- "
                 f"{result.std_over_simulators:.3f}** (mean over {values.shape[0]} simulators x {values.shape[1]} "
                 "trials; +- is the std of the per-simulator means)")
    return "\n".join(lines)


def comparison_table(results: list["EvaluationResult"]) -> str:
    """Table 6/7 form: one row per method with mean and spread."""
    lines = ["| method | metric | mean | std over simulators | simulators x trials | protocol |",
             "|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r.label} | {r.metric_name} | {r.mean:.3f} | {r.std_over_simulators:.3f} | "
                     f"{r.values.shape[0]} x {r.values.shape[1]} | {r.protocol} |")
    return "\n".join(lines)


def paired_table(pairs: list[dict]) -> str:
    """Rows of :func:`~torchrl_fluid.evaluation.paired_difference` as a Markdown table."""
    lines = ["| method | against | metric | mean difference | stderr (paired) | simulators above / below / level | total |",
             "|---|---|---|---|---|---|---|"]
    for p in pairs:
        lines.append(f"| {p['a']} | {p['b']} | {p['metric']} | {p['mean_difference']:+.3f} | {p['stderr']:.3f} | "
                     f"{p['simulators_above']} / {p['simulators_below']} / {p['simulators_level']} | "
                     f"{p['episodes_a']:g} vs {p['episodes_b']:g} |")
    return "\n".join(lines)


def results_markdown(rows: list[dict]) -> str:
    """Result rows (``summary()`` dicts, with optional ``frames`` and ``train_hours``) as a Markdown table.

    The training budget stands beside the score, so runs of unequal length are not compared unawares.
    """
    lines = ["| method | metric | mean | std over simulators | stderr | simulators x trials | frames | train hours "
             "| protocol |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        frames = f"{r['frames']:,}" if r.get("frames") is not None else "-"
        hours = f"{r['train_hours']:.2f}" if r.get("train_hours") is not None else "-"
        lines.append(f"| {r['label']} | {r['metric']} | {r['mean']:.3f} | {r['std_over_simulators']:.3f} | "
                     f"{r.get('stderr', float('nan')):.3f} | {r['num_simulators']} x {r['trials']} | {frames} "
                     f"| {hours} | {r.get('protocol', 'episode')} |")
    return "\n".join(lines)
