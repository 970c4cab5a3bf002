"""Start layouts of targeted scooping: how often a single scooping pass could succeed at all.

A success (both good balls lifted, no bad one in the spoon) in one pass
needs the two good balls in the bowl together. The bowl holds two balls
side by side only when they fit between its walls, and it can slide under a
ball only when the ball floats (one resting on the floor has no gap under
it). These statistics read the reset tensordicts of the evaluation protocol
(:func:`~torchrl_fluid.evaluation.protocol_resets`), so they describe
exactly the episodes a Table 7 evaluation runs, without simulating a step.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase

from .protocol import protocol_resets


def start_layouts(td: TensorDictBase) -> dict[str, torch.Tensor]:
    """Per-scene facts of a TargetedScoop2D reset tensordict with two good balls.

    Returns (B,) tensors:

    * ``gap``: distance in x between the good balls' centres;
    * ``both_float``: both good balls are lighter than water (density ratio < 1);
    * ``pairable``: both float and fit in the bowl side by side
      (gap + their radii <= the bowl's inner width at the base, width - thickness);
    * ``bad_between``: a floating bad ball lies between them in x (a push
      that brings one good ball to the other pushes it along too).

    Raises:
        ValueError: when a scene does not mark exactly two good balls.
    """
    mask = td.get("ball_mask").bool()
    good = (td.get("task") > 0.5) & mask
    counts = good.sum(-1)
    if not bool((counts == 2).all()):
        raise ValueError(f"start_layouts needs exactly 2 good balls per scene; got counts {counts.tolist()}")
    x = td.get("balls")[..., 0]
    radius = td.get(("sim_params", "ball_radius"))
    floating = td.get(("sim_params", "density_ratio")) < 1.0
    shape = td.get(("sim_params", "spoon_shape"))
    idx = torch.sort(good.to(torch.int8), dim=-1, descending=True, stable=True).indices[:, :2]
    xg, rg, fg = x.gather(1, idx), radius.gather(1, idx), floating.gather(1, idx)
    gap = (xg[:, 0] - xg[:, 1]).abs()
    both_float = fg.all(-1)
    inner = shape[:, 0] - shape[:, 4]
    pairable = both_float & (gap + rg.sum(-1) <= inner)
    lo, hi = xg.min(-1).values, xg.max(-1).values
    between = mask & ~good & floating & (x > lo[:, None]) & (x < hi[:, None])
    return {"gap": gap, "both_float": both_float, "pairable": pairable, "bad_between": between.any(-1)}


@torch.no_grad()
def protocol_start_layouts(env, num_simulators: int = 20, trials: int = 3, seed: int = 12345,
                           protocol: str = "continual") -> dict[str, torch.Tensor]:
    """:func:`start_layouts` of every protocol episode, as (num_simulators, trials) tensors
    (the layout of :attr:`EvaluationResult.values`).

    The layouts and tasks are those :func:`~torchrl_fluid.evaluation.evaluate` meets with the same env
    settings, batch size, seed and ``protocol`` (each reset draws them for the whole batch).
    """
    out = {}
    for batch, td in protocol_resets(env, num_simulators, trials, seed, protocol=protocol):
        for key, value in start_layouts(td).items():
            table = out.setdefault(key, torch.zeros(num_simulators, trials, dtype=value.dtype))
            for k, (s, t) in enumerate(batch):
                table[s, t] = value[k]
    return out


def targeted_layout_statistics(env, num_simulators: int = 20, trials: int = 3, seed: int = 12345,
                               protocol: str = "continual") -> dict:
    """:func:`start_layouts` over the protocol's episodes (the env's distribution, ``seed``).

    Returns the fraction of episodes with both good balls floating
    (``both_float``), with the pair already fitting the bowl
    (``pairable_at_start``), and with both floating and a floating bad ball
    between them (``both_float_bad_between``), and the quartiles of the good
    balls' gap.
    """
    episodes = num_simulators * trials
    cat = {k: v.flatten() for k, v in protocol_start_layouts(env, num_simulators, trials, seed, protocol).items()}
    q = torch.quantile(cat["gap"].float(), torch.tensor([0.25, 0.5, 0.75]))
    return {"episodes": episodes,
            "both_float": round(float(cat["both_float"].float().mean()), 4),
            "pairable_at_start": round(float(cat["pairable"].float().mean()), 4),
            "both_float_bad_between": round(float((cat["bad_between"] & cat["both_float"]).float().mean()), 4),
            "gap_quartiles": [round(float(v), 4) for v in q]}


def successes_by_layout(result, layouts: dict[str, torch.Tensor]) -> dict:
    """Where a Table 7 result's successes came from: counts of episodes and successes whose good pair
    fitted the bowl at the start, floated but started apart, or had a ball on the floor.

    ``result`` is an :class:`~torchrl_fluid.evaluation.EvaluationResult` of the same protocol as
    ``layouts`` (:func:`protocol_start_layouts`: same env distribution, simulators, trials, seed).
    """
    values = result.values
    if tuple(values.shape) != tuple(layouts["pairable"].shape):
        raise ValueError(f"the result has {tuple(values.shape)} simulators x trials but the layouts "
                         f"{tuple(layouts['pairable'].shape)}; run both on the same protocol")
    success = values > 0.5
    groups = {"pairable_at_start": layouts["pairable"],
              "both_float_apart": layouts["both_float"] & ~layouts["pairable"],
              "a_good_ball_sunk": ~layouts["both_float"]}
    return {name: {"episodes": int(m.sum()), "successes": int((success & m).sum())} for name, m in groups.items()}
