"""The juggling task of section 5.4: swap two adjacent balls, keep the third in place.

Three balls start in the air, left to right, at their balancing targets (the
"start targets", (B, N, 3)). An instruction names two adjacent balls *by
rank*: rank 0 is the ball whose start target has the smallest x, rank N-1 the
largest (ties broken by slot index). The two exchange targets; the others keep
theirs. Each ball is then put in a category by where it is relative to its
target along x (the axis the balls swap along): moving right (target
velocity +0.5 m/s), moving left (-0.5) or standing still (0). The category
is re-decided every ``keep_steps`` control steps (Table 10: 200, also the
episode length, so one decision per episode at the paper's settings).

Everything here is pure, batched torch; the env keeps the tensors:

* "swap" (B, 2) int64: the instruction, the two ranks in increasing order.
* "ball_target" (B, N, 3): the targets after the swap (:func:`swap_targets`).
* "target_velocity" (B, N): v*_x of each ball (:func:`target_velocity`).

Readings of the paper: the category's tolerance is not given; a ball counts
as at its target within ``tolerance`` = 0.05 m along x (one ball radius of
the default simulator), so a ball that is not ``tolerance`` away stands still.
"Swapped" (:func:`swaps_completed`) is not defined by the paper; we call a
swap complete when both swapped balls are within 0.1 m (two radii) of their
new targets and no present ball has fallen below ``floor_height``.
"""
from __future__ import annotations

import torch

#: Table 10: control steps a category is kept before it is re-decided.
KEEP_STEPS = 200
#: Section 5.4: the target speed along x of a moving ball (m/s).
SWAP_SPEED = 0.5
#: Along x, a ball closer than this to its target stands still (m).
CATEGORY_TOLERANCE = 0.05
#: A swapped ball within this distance of its new target has arrived (m).
ARRIVAL_TOLERANCE = 0.1
#: A ball whose centre is below this height has fallen (m; the default nozzles are at 0.08 m).
FLOOR_HEIGHT = 0.1


def ball_ranks(start_targets: torch.Tensor) -> torch.Tensor:
    """(B, N) int64: slot of the ball of each rank (left to right by start-target x, ties by slot)."""
    if start_targets.dim() != 3 or start_targets.shape[-1] != 3:
        raise ValueError(f"start_targets must have shape (B, N, 3); got {tuple(start_targets.shape)}")
    return torch.sort(start_targets[..., 0], dim=-1, stable=True).indices


def check_swap(swap, num_balls: int, batch_size: int | None = None) -> torch.Tensor:
    """The instruction as a (B, 2) int64 tensor of ranks in increasing order, or a ValueError.

    Args:
        swap: (2,) or (B, 2) integer ranks of two adjacent balls, e.g. (0, 1) or (2, 1).
        num_balls: N, the balls in the scene (ranks 0..N-1).
        batch_size: B, to broadcast a (2,) instruction (default: 1 or swap's B).
    """
    t = torch.as_tensor(swap)
    if t.dtype == torch.bool or t.is_complex() or (t.dtype.is_floating_point and not bool((t == t.round()).all())):
        raise ValueError(f"a swap instruction holds two integer ball ranks; got {t.tolist()} ({t.dtype})")
    t = t.long()
    if t.dim() == 1:
        t = t.unsqueeze(0)
    if t.dim() != 2 or t.shape[-1] != 2:
        raise ValueError(f"a swap instruction names exactly two balls: shape (2,) or (B, 2); got {tuple(torch.as_tensor(swap).shape)}")
    if batch_size is not None:
        if t.shape[0] == 1:
            t = t.expand(batch_size, 2)
        elif t.shape[0] != batch_size:
            raise ValueError(f"swap must have shape (2,) or ({batch_size}, 2); got {tuple(t.shape)}")
    if bool(((t < 0) | (t >= num_balls)).any()):
        raise ValueError(f"swap ranks must lie in [0, {num_balls - 1}] (left to right); got {t.tolist()}")
    if bool(((t[:, 0] - t[:, 1]).abs() != 1).any()):
        raise ValueError(f"a swap exchanges two adjacent balls (ranks i and i+1, valid: "
                         f"{[(i, i + 1) for i in range(num_balls - 1)]}); got {t.tolist()}")
    return t.sort(-1).values.contiguous()


def swap_slots(start_targets: torch.Tensor, swap) -> torch.Tensor:
    """(B, 2) int64: the slots of the two balls the instruction names (left one first)."""
    ranks = ball_ranks(start_targets)
    s = check_swap(swap, start_targets.shape[1], start_targets.shape[0])
    return torch.gather(ranks, 1, s)


def swap_targets(start_targets: torch.Tensor, swap) -> torch.Tensor:
    """(B, N, 3): the targets after the swap: the two named balls exchange start targets."""
    slots = swap_slots(start_targets, swap)
    out = start_targets.clone()
    rows = torch.arange(start_targets.shape[0], device=start_targets.device)
    a, b = slots[:, 0], slots[:, 1]
    out[rows, a] = start_targets[rows, b]
    out[rows, b] = start_targets[rows, a]
    return out


def target_velocity(positions: torch.Tensor, targets: torch.Tensor, tolerance: float = CATEGORY_TOLERANCE,
                    speed: float = SWAP_SPEED) -> torch.Tensor:
    """(B, N): +speed for a ball left of its target by more than ``tolerance`` along x, -speed right of it, else 0.

    Args:
        positions: (B, N, >= 1) ball rows starting with x (e.g. the "balls" entry).
        targets: (B, N, 3) (or (B, N, >= 1)) targets starting with x.
    """
    if not tolerance >= 0:
        raise ValueError(f"tolerance must be >= 0 (metres along x); got {tolerance!r}")
    gap = targets[..., 0] - positions[..., 0]
    v = torch.zeros_like(gap)
    v = torch.where(gap > tolerance, torch.full_like(gap, speed), v)
    return torch.where(gap < -tolerance, torch.full_like(gap, -speed), v)


def update_target_velocity(current: torch.Tensor, step_count: torch.Tensor, positions: torch.Tensor,
                           targets: torch.Tensor, keep_steps: int = KEEP_STEPS,
                           tolerance: float = CATEGORY_TOLERANCE, speed: float = SWAP_SPEED) -> torch.Tensor:
    """The categories in force after this step: re-decided in the scenes whose ``step_count`` is a multiple of ``keep_steps``.

    Args:
        current: (B, N) target velocities in force.
        step_count: (B, 1) or (B,) control steps since reset (0 at reset: a
            reset scene always decides).
        positions, targets: as for :func:`target_velocity`.
    """
    if not isinstance(keep_steps, int) or keep_steps < 1:
        raise ValueError(f"keep_steps must be an int >= 1 (Table 10: {KEEP_STEPS}); got {keep_steps!r}")
    decide = (step_count.reshape(-1) % keep_steps == 0).unsqueeze(-1)
    return torch.where(decide, target_velocity(positions, targets, tolerance, speed).to(current.dtype), current)


def swaps_completed(balls: torch.Tensor, ball_mask: torch.Tensor, start_targets: torch.Tensor, swap,
                    tolerance: float = ARRIVAL_TOLERANCE, floor_height: float = FLOOR_HEIGHT) -> torch.Tensor:
    """(B,) bool: both swapped balls within ``tolerance`` (3D distance) of their new targets, no present ball fallen.

    Count the instructions of an episode for which this becomes true to get
    the number of swaps completed.
    """
    targets = swap_targets(start_targets, swap)
    slots = swap_slots(start_targets, swap)
    dist = (balls[..., 0:3] - targets).norm(dim=-1)  # (B, N)
    arrived = torch.gather(dist, 1, slots) <= tolerance
    present = torch.gather(ball_mask.bool(), 1, slots)
    fallen = (ball_mask.bool() & (balls[..., 1] < floor_height)).any(-1)
    return (arrived & present).all(-1) & ~fallen
