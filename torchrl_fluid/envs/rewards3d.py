"""The 3D benchmarks' rewards (equations 10-12) as pure, vectorised torch functions.

Like :mod:`torchrl_fluid.envs.rewards` for the 2D tasks, they read only
entries the 3D envs write into every step's tensordict plus a task, so a
replay buffer can recompute the reward of a stored transition under another
task (hindsight relabelling) and get exactly what the env would have paid.
Pass the post-step entries (``td["next"]``). The entries read:

* "balls" (B, N, 13): x, y, z, qw, qx, qy, qz, vx, vy, vz, wx, wy, wz (y up).
* "ball_mask" (B, N) bool: masked slots contribute nothing to any sum.
* "contacts" (B, N, 5) bool, columns :data:`CONTACT_KINDS` (hits of the last
  control step).
* "key_hits" (B, K, N) int and "key_hit_time" (B, K, N) float (music only).

The task entries (the env writes them; a relabeller passes other values):

* balancing: "ball_target" (B, N, 3), x_i*.
* juggling: "ball_target" (B, N, 3), the targets after the swap, and
  "target_velocity" (B, N), the target velocity along x (-0.5, 0 or +0.5,
  :mod:`torchrl_fluid.envs.juggle_tasks`).
* music: "note_key" (B, 1) int64 (key index of the next note, -1 when the
  script is over), "note_time" (B, 1) its target time t* in seconds,
  "note_x" (B, 1) the x of that key's centre, "target_ball" (B, 1) int64 (the
  slot that should play it, -1 none; :mod:`torchrl_fluid.envs.music`).

Readings of the paper, each written where it is used:

* Equation 10's "hits boundary" is the cuboid region's boundary: contact
  column "cuboid" (at test time the cuboid is removed and the term is 0).
* Equation 11 is garbled in the paper's text; we read it as
  ``w_x sum_i exp(-|[x_i]_vert - [x_i*]_vert|^2) + w_v sum_i
  exp(-|[v_i]_hor - [v_i*]_hor|^2) - w_hit sum_i I(ball i hits the scene
  boundary)``. Vertical is y. Horizontal is the x-z plane by default
  (``horizontal_axes=(0, 2)``) with the target velocity (v*_x, 0): the
  position term is vertical only, so without the z velocity term nothing but
  the wall penalty would keep the balls from drifting in depth; the x-only
  reading is ``horizontal_axes=(0,)``. "Scene boundary" is the box's walls
  (contact column "wall").
* Equation 12: see :func:`music_reward`.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase

#: The columns of the "contacts" entry, in order.
CONTACT_KINDS = ("wall", "ball", "cuboid", "strainer", "key")


def _check_kinds(kinds: tuple) -> None:
    if not kinds or any(k not in CONTACT_KINDS for k in kinds):
        raise ValueError(f"hit_kinds must be a non-empty tuple of contact kinds among {CONTACT_KINDS}; got {kinds!r}")


@dataclass(frozen=True)
class BalanceRewardConfig:
    """Coefficients of equation 10 (Table 10: w_x, w_v, w_hit = 2.5, 1.5, 25).

    Attributes:
        hit_kinds: the contact kinds that count as "hits the boundary" (the
            cuboid's faces); a ball touching several counts once.
    """

    w_x: float = 2.5
    w_v: float = 1.5
    w_hit: float = 25.0
    hit_kinds: tuple = ("cuboid",)

    def __post_init__(self):
        _check_kinds(self.hit_kinds)


@dataclass(frozen=True)
class JuggleRewardConfig:
    """Coefficients of equation 11 (Table 10: w_x, w_v, w_hit = 1.5, 3, 25) and our reading of it.

    Attributes:
        vertical_axis: the axis of [x]_vert (1: y is up).
        horizontal_axes: the axes of [v]_hor: (0, 2), the x-z plane (default),
            or (0,), x only. The target velocity is (v*_x, 0) in that plane.
        hit_kinds: the contact kinds that count as "hits the scene boundary".
    """

    w_x: float = 1.5
    w_v: float = 3.0
    w_hit: float = 25.0
    vertical_axis: int = 1
    horizontal_axes: tuple = (0, 2)
    hit_kinds: tuple = ("wall",)

    def __post_init__(self):
        _check_kinds(self.hit_kinds)
        if self.horizontal_axes not in ((0, 2), (0,)):
            raise ValueError(f"horizontal_axes must be (0, 2) (the x-z plane) or (0,) (x only); got {self.horizontal_axes!r}")
        if self.vertical_axis != 1:
            raise ValueError(f"vertical_axis must be 1 (y is up); got {self.vertical_axis!r}")


@dataclass(frozen=True)
class MusicRewardConfig:
    """Coefficients of equation 12 (Table 10: w_x, w_over, w_right, w_t, w_wrong = 0.05, 10, 35, 0.6, 15).

    Attributes:
        window: dt, the half-width in seconds of the timing window
            [t* - dt, t* + dt]. The paper does not give it; 0.15 s is 25
            control steps of 0.006 s, about a quarter of the 0.6-0.7 s between
            the notes of the shipped melodies.
        arena_x, arena_z: the far ends of the scene along x and z that r_sep
            pushes the non-target balls to (default: the walls of the default
            1.6 x 0.96 x 0.64 box at 80 cells, 1.5 cells inside the domain).
    """

    w_x: float = 0.05
    w_over: float = 10.0
    w_right: float = 35.0
    w_t: float = 0.6
    w_wrong: float = 15.0
    window: float = 0.15
    arena_x: tuple = (0.03, 1.55)
    arena_z: tuple = (0.03, 0.59)

    def __post_init__(self):
        if not self.window > 0:
            raise ValueError(f"window (dt, seconds) must be > 0; got {self.window!r}")
        for name in ("arena_x", "arena_z"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name} must be (lo, hi) with lo < hi; got {getattr(self, name)!r}")


BALANCE_REWARD = BalanceRewardConfig()
JUGGLE_REWARD = JuggleRewardConfig()
MUSIC_REWARD = MusicRewardConfig()


# ------------------------------------------------------------------ helpers
def _entry(td: TensorDictBase, task, key: str) -> torch.Tensor:
    """A task entry: from ``task`` when it holds ``key``, else from the tensordict."""
    if isinstance(task, (Mapping, TensorDictBase)) and key in task.keys():
        return torch.as_tensor(task[key])
    if key not in td.keys():
        raise KeyError(f"the reward needs the task entry {key!r}: neither the tensordict nor the task holds it")
    return td.get(key)


def _hits(td: TensorDictBase, kinds: tuple) -> torch.Tensor:
    """(B, N) bool: ball touched any of ``kinds`` in the last control step."""
    contacts = td.get("contacts").bool()
    cols = [CONTACT_KINDS.index(k) for k in kinds]
    return contacts[..., cols].any(-1)


def _check_shape(name: str, x: torch.Tensor, shape: tuple) -> None:
    if tuple(x.shape) != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}; got {tuple(x.shape)}")


# ------------------------------------------------------------------ equation 10
def balance_reward(td: TensorDictBase, task: torch.Tensor | None = None,
                   config: BalanceRewardConfig = BALANCE_REWARD) -> torch.Tensor:
    """Equation 10: sum_i [w_x exp(-|x_i - x_i*|^2) + w_v exp(-|v_i|^2)] - w_hit sum_i I(i hits the cuboid).

    Args:
        td: post-step entries "balls", "ball_mask", "contacts" (and
            "ball_target" when ``task`` is None).
        task: (B, N, 3) targets x_i* (default: the td's "ball_target").

    Returns:
        (B, 1) float32.
    """
    balls = td.get("balls")
    mask = td.get("ball_mask").bool()
    target = td.get("ball_target") if task is None else torch.as_tensor(task)
    _check_shape("ball_target", target, (*balls.shape[:-1], 3))
    target = target.to(balls.dtype)
    pos2 = ((balls[..., 0:3] - target) ** 2).sum(-1)
    vel2 = (balls[..., 7:10] ** 2).sum(-1)
    per_ball = config.w_x * torch.exp(-pos2) + config.w_v * torch.exp(-vel2) - config.w_hit * _hits(td, config.hit_kinds).to(balls.dtype)
    return (per_ball * mask).sum(-1, keepdim=True).to(torch.float32)


# ------------------------------------------------------------------ equation 11
def juggle_reward(td: TensorDictBase, task: Mapping | TensorDictBase | None = None,
                  config: JuggleRewardConfig = JUGGLE_REWARD) -> torch.Tensor:
    """Equation 11 (our reading, module docstring): vertical position, horizontal velocity, wall hits.

    ``w_x sum_i exp(-(y_i - y_i*)^2) + w_v sum_i exp(-|[v_i]_hor - [v_i*]_hor|^2)
    - w_hit sum_i I(i hits a wall)`` with [v*]_hor = (v*_x, 0) in the x-z plane
    (or v*_x alone with ``horizontal_axes=(0,)``).

    Args:
        td: post-step entries "balls", "ball_mask", "contacts" and the task
            entries "ball_target" (B, N, 3), "target_velocity" (B, N).
        task: a mapping holding "ball_target" and/or "target_velocity" to
            use instead of the td's (the other is read from the td).

    Returns:
        (B, 1) float32.
    """
    balls = td.get("balls")
    mask = td.get("ball_mask").bool()
    target = _entry(td, task, "ball_target").to(balls.dtype)
    v_target = _entry(td, task, "target_velocity").to(balls.dtype)
    _check_shape("ball_target", target, (*balls.shape[:-1], 3))
    _check_shape("target_velocity", v_target, balls.shape[:-1])
    ax = config.vertical_axis
    vert2 = (balls[..., ax] - target[..., ax]) ** 2
    vx_err2 = (balls[..., 7] - v_target) ** 2
    hor2 = vx_err2 + balls[..., 9] ** 2 if 2 in config.horizontal_axes else vx_err2
    hits = _hits(td, config.hit_kinds).to(balls.dtype)
    per_ball = config.w_x * torch.exp(-vert2) + config.w_v * torch.exp(-hor2) - config.w_hit * hits
    return (per_ball * mask).sum(-1, keepdim=True).to(torch.float32)


# ------------------------------------------------------------------ equation 12
def separation_targets(balls: torch.Tensor, target_ball: torch.Tensor,
                       config: MusicRewardConfig = MUSIC_REWARD) -> torch.Tensor:
    """x_i* of r_sep: for each ball the far corner of the arena, in the x-z plane, away from the target ball.

    Our reading of "push the other two balls from the target ball along the
    x- and z-axes as far as possible": along x, the end of ``arena_x`` on the
    ball's side of the target ball (the farther end on a tie); the same along
    z. The height is left free (y* = the ball's own y), so the distance is
    measured in the x-z plane.

    Args:
        balls: (B, N, >= 3) rows starting x, y, z.
        target_ball: (B, 1) or (B,) int64 slot of the target ball (-1: none;
            the targets are then the balls' own positions).

    Returns:
        (B, N, 3) target points.
    """
    tb = target_ball.reshape(-1).long()
    pos = balls[..., 0:3]
    safe = tb.clamp(min=0)
    ref = pos[torch.arange(pos.shape[0], device=pos.device), safe]  # (B, 3) target ball's position
    out = pos.clone()
    for axis, (lo, hi) in ((0, config.arena_x), (2, config.arena_z)):
        c = pos[..., axis]
        r = ref[:, axis : axis + 1]
        tie_far = torch.where(r - lo > hi - r, torch.full_like(r, lo), torch.full_like(r, hi))
        far = torch.where(c < r, torch.full_like(c, lo), torch.where(c > r, torch.full_like(c, hi), tie_far.expand_as(c)))
        out[..., axis] = far
    return torch.where((tb >= 0).view(-1, 1, 1), out, pos)


def music_reward(td: TensorDictBase, task: Mapping | TensorDictBase | None = None,
                 config: MusicRewardConfig = MUSIC_REWARD) -> torch.Tensor:
    """Equation 12: r = r_over + r_hit + r_sep for the next note of the script.

    Our reading (the paper's text, section 5.5), with i the target ball, k*
    the next note's key, t* its target time and t the time of the target
    ball's first key hit in this control step:

    * r_over = -w_over when the target ball hits any key with |t - t*| > dt
      ("failure to meet the timing requirement would receive a penalty of
      w_over"; the formula's indicator is "hits key note", any key).
    * r_hit, only when the target ball hits a key with |t - t*| <= dt:
      ``w_right I(it hits k*) - w_wrong I(it hits another key) |x_i - x_k*|
      - w_t |t - t*|``. The keys lie along x and span the box's depth, so the
      distance to the right key is measured along x (ball centre to the key's
      centre). Hitting k* and another key in one step pays both terms.
    * r_sep = -sum_{j != i, present} w_x |x_j - x_j*|, x_j* from
      :func:`separation_targets` (distance in the x-z plane).
    * Hits of the non-target balls are not rewarded or penalised (r_sep
      keeps them away from the keys), and a note whose window passes without
      a hit earns nothing; the script moves on (:mod:`torchrl_fluid.envs.music`).
    * With no next note ("note_key" or "target_ball" -1) the reward is 0.

    Args:
        td: post-step entries "balls", "ball_mask", "key_hits" (B, K, N),
            "key_hit_time" (B, K, N) and the task entries "note_key",
            "note_time", "note_x", "target_ball" (each (B, 1)).
        task: a mapping with any of those task entries to use instead of the td's.

    Returns:
        (B, 1) float32.
    """
    balls = td.get("balls")
    mask = td.get("ball_mask").bool()
    B, N = mask.shape
    key = _entry(td, task, "note_key").reshape(B).long()
    t_star = _entry(td, task, "note_time").reshape(B).to(balls.dtype)
    key_x = _entry(td, task, "note_x").reshape(B).to(balls.dtype)
    tb = _entry(td, task, "target_ball").reshape(B).long()
    hits = td.get("key_hits")
    times = td.get("key_hit_time").to(balls.dtype)
    K = hits.shape[1]
    if K == 0:
        raise ValueError("the music reward needs a scene with keys: key_hits has K = 0 keys")
    if hits.shape != (B, K, N) or times.shape != (B, K, N):
        raise ValueError(f"key_hits and key_hit_time must have shape (B, K, N) = ({B}, K, {N}); "
                         f"got {tuple(hits.shape)} and {tuple(times.shape)}")
    if bool(((key >= K) | (key < -1)).any()) or bool(((tb >= N) | (tb < -1)).any()):
        raise ValueError(f"note_key must lie in [-1, {K - 1}] and target_ball in [-1, {N - 1}]; "
                         f"got {key.tolist()} and {tb.tolist()}")
    active = (key >= 0) & (tb >= 0)
    dev = balls.device
    rows = torch.arange(B, device=dev)
    active = active & mask[rows, tb.clamp(min=0)]
    tb_hits = hits[rows, :, tb.clamp(min=0)] > 0  # (B, K) keys the target ball hit
    tb_times = times[rows, :, tb.clamp(min=0)]
    any_hit = tb_hits.any(-1) & active
    t_hit = torch.where(tb_hits, tb_times, torch.full_like(tb_times, float("inf"))).min(-1).values
    t_hit = torch.where(any_hit, t_hit, t_star)
    late = (t_hit - t_star).abs()
    in_window = any_hit & (late <= config.window)
    r_over = -config.w_over * (any_hit & ~in_window).to(balls.dtype)
    right = tb_hits[rows, key.clamp(min=0)]
    wrong = (tb_hits & (torch.arange(K, device=dev) != key.clamp(min=0).unsqueeze(-1))).any(-1)
    dist_key = (balls[rows, tb.clamp(min=0), 0] - key_x).abs()
    r_hit = in_window.to(balls.dtype) * (config.w_right * right.to(balls.dtype)
                                         - config.w_wrong * wrong.to(balls.dtype) * dist_key
                                         - config.w_t * late)
    sep_target = separation_targets(balls, tb, config)
    dxz = torch.stack([balls[..., 0] - sep_target[..., 0], balls[..., 2] - sep_target[..., 2]], -1).norm(dim=-1)
    others = mask & (torch.arange(N, device=dev) != tb.unsqueeze(-1)) & active.unsqueeze(-1)
    r_sep = -config.w_x * (dxz * others).sum(-1)
    r = torch.where(active, r_over + r_hit + r_sep, torch.zeros_like(r_sep))
    return r.unsqueeze(-1).to(torch.float32)
