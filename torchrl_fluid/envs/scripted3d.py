"""Hand-designed feedback controllers of the 3D spout benchmarks, as TorchRL policy modules.

Baselines, not solutions: each is a few lines of proportional-derivative
(PD) feedback that a reader can check against the physics, batched over the
env's scenes, pure torch and deterministic (no state between calls; what
they need of time they read from the tensordict).

The env's action is an *acceleration* of each spout's q = (x_X, x_Z, w_XY)
(scaled to Table 10's bounds) and its out-flux, so every controller drives
a spout to a reference pose with one PD law on the spout's own state
(``spouts[..., 0:3]`` the pose, ``spouts[..., 3:6]`` its velocity)::

    a = kp (q_ref - q) - kd q_dot             (m/s^2, rad/s^2), then / bound -> [-1, 1]

with kp = 20000 /s^2 and kd = 283 /s (critically damped; the acceleration
bounds saturate on any move of more than a few centimetres, since catching a
falling ball is a race: gentler gains of 800 and 60 balanced Balance3D's
balls for 57 frames instead of 95 on the same 8 simulators).

What they share is how a jet moves a ball sideways: a jet that meets a ball
off centre pushes it away from the nozzle's side, so a controller places its
nozzle a little way behind the ball, on the far side from where the ball
should go, and on the side it moves toward to brake it
(:meth:`_SpoutController.steer`); where that place lies beyond the nozzles'
x range, the nozzle tilts so its jet still passes through it. What differs per
benchmark is which ball each spout serves, where it should go and how much
water it gets:

* :class:`ScriptedBalancePolicy` (Balance3D): each spout serves the most
  urgent ball of its half of the region and bounces it up toward its target.
* :class:`ScriptedJugglePolicy` (Juggle3D): the same, with targets that carry
  the swapped pair past each other.
* :class:`ScriptedMusicPolicy` (MusicPlayer3D): the spout nearer the note's
  key carries the note's target ball under the key and launches it toward
  the keys just before the note's time; the other sends no water.

:class:`ZeroFluxPolicy` is the do-nothing reference: spouts at rest, no water.
"""
from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from .juggle_tasks import swap_slots

#: Spout position PD gains (1/s^2, 1/s): critically damped, stiff enough that the acceleration bounds saturate
#: on any move of more than a few centimetres (a catch is a race), ~0.03 s to settle.
POSITION_GAINS = (20000.0, 283.0)
#: Spout angle PD gains toward pointing up (1/s^2, 1/s).
ANGLE_GAINS = (400.0, 40.0)
UP = math.pi / 2
#: The controllers read only the observation, not the drawn gravity: their predictions use Earth's (m/s^2).
NOMINAL_GRAVITY = 9.81


def _check_batch(module, tensordict: TensorDictBase) -> int:
    if tensordict.batch_dims != 1:
        raise ValueError(f"{type(module).__name__} needs a tensordict with one batch dimension (scenes); "
                         f"got batch size {tuple(tensordict.batch_size)}")
    return int(tensordict.batch_size[0])


class _SpoutController(TensorDictModuleBase):
    """What every 3D controller shares: the env's bounds and the PD law from a reference pose to an action.

    Args:
        acceleration_bounds: ((lo_x, lo_z, lo_w), (hi_x, hi_z, hi_w)) of the env's
            action scale (``env.pool.acceleration_bounds``).
        position_bounds: ((x0, z0, w0), (x1, z1, w1)) the spouts may reach
            (``env.pool.cfg.position_bounds``); references are clamped inside.
        control_dt: seconds per control step (``env.pool.control_dt``).
        nozzle_height: y of the nozzles (m).
        position_gains: (kp, kd) of the spouts' PD law (1/s^2, 1/s).
        steer_gain, steer_damping, max_offset: how far from the ball a jet is
            aimed to move it (1, s, m): see :meth:`steer`.
    """

    out_keys = ["action"]

    def __init__(self, acceleration_bounds, position_bounds, control_dt: float, nozzle_height: float,
                 position_gains=POSITION_GAINS, steer_gain: float = 0.5, steer_damping: float = 0.05,
                 max_offset: float = 0.04):
        super().__init__()
        if not (steer_gain >= 0 and steer_damping >= 0 and max_offset >= 0):
            raise ValueError(f"steer_gain, steer_damping and max_offset must be >= 0; got {steer_gain!r}, "
                             f"{steer_damping!r}, {max_offset!r}")
        self.steer_gain, self.steer_damping = float(steer_gain), float(steer_damping)
        self.max_offset = float(max_offset)
        self.position_gains = tuple(float(g) for g in position_gains)
        lo, hi = (torch.tensor(b, dtype=torch.float32) for b in acceleration_bounds)
        if lo.shape != (3,) or hi.shape != (3,) or not bool((hi > lo).all()):
            raise ValueError(f"acceleration_bounds must be ((lo_x, lo_z, lo_w), (hi_x, hi_z, hi_w)) with hi > lo; "
                             f"got {acceleration_bounds!r}")
        plo, phi = (torch.tensor(b, dtype=torch.float32) for b in position_bounds)
        if plo.shape != (3,) or phi.shape != (3,) or not bool((phi > plo).all()):
            raise ValueError(f"position_bounds must be ((x0, z0, w0), (x1, z1, w1)) with x1 > x0, z1 > z0 and "
                             f"w1 > w0; got {position_bounds!r}")
        if not control_dt > 0:
            raise ValueError(f"control_dt must be > 0 seconds; got {control_dt!r}")
        self.acc_lo, self.acc_hi = lo, hi
        self.pos_lo, self.pos_hi = plo, phi
        self.control_dt = float(control_dt)
        self.nozzle_height = float(nozzle_height)

    @classmethod
    def from_env(cls, env, **kwargs):
        """Read the bounds, the control step and the nozzle height from a 3D env (or one wrapped in transforms)."""
        base = getattr(env, "base_env", env)
        pool = base.pool
        return cls(pool.acceleration_bounds, pool.cfg.position_bounds, pool.control_dt, pool.cfg.nozzle_height,
                   **kwargs)

    def steer(self, ball: torch.Tensor, goal_xz: torch.Tensor, height: torch.Tensor | None = None
              ) -> tuple[torch.Tensor, torch.Tensor]:
        """Where to aim a jet so the ball drifts toward ``goal_xz``: (nozzle x-z (..., 2), nozzle angle (...)).

        The shift is ``steer_gain`` times the ball's miss from the goal, less
        ``steer_damping`` times its velocity, at most ``max_offset``; the jet
        is aimed that far *behind* the ball (a jet pushes a ball it meets off
        centre away from the nozzle's side). The nozzle stands under the aim
        point, clamped to its range; where the aim lies outside the x range,
        the nozzle tilts so its jet passes through the aim point at the
        ball's height (``height`` above the nozzle), within the angle bounds.

        Args:
            ball: (..., 13) rows of ``"balls"``.
            goal_xz: (..., 2) where the ball should go.
            height: (...) the ball's height above the nozzles (default: from ``ball``).
        """
        pos, vel = ball[..., [0, 2]], ball[..., [7, 9]]
        shift = (self.steer_gain * (goal_xz - pos) - self.steer_damping * vel).clamp(-self.max_offset, self.max_offset)
        aim = pos - shift
        nozzle = aim.clamp(self.pos_lo[:2], self.pos_hi[:2])
        h = (ball[..., 1] - self.nozzle_height).clamp(min=0.05) if height is None else height
        angle = torch.atan2(h, aim[..., 0] - nozzle[..., 0]).clamp(float(self.pos_lo[2]), float(self.pos_hi[2]))
        return nozzle, angle

    def spout_action(self, spouts: torch.Tensor, ref_xz: torch.Tensor, flux: torch.Tensor,
                     ref_angle: torch.Tensor | None = None) -> torch.Tensor:
        """(B, S * 4) action in [-1, 1]: PD of each spout toward (ref_x, ref_z, ref_angle), and its flux in [0, 1].

        Args:
            spouts: (B, S, 7) the observation (pose, velocity, flux).
            ref_xz: (B, S, 2) reference nozzle positions (clamped to the bounds).
            flux: (B, S) out-flux in [0, 1] (clamped).
            ref_angle: (B, S) nozzle angles w_XY (default: pointing up, pi / 2).
        """
        kp, kd = self.position_gains
        ka, kw = ANGLE_GAINS
        ref = ref_xz.clamp(self.pos_lo[:2], self.pos_hi[:2])
        w = torch.full_like(spouts[..., 2], UP) if ref_angle is None else ref_angle
        acc_xz = kp * (ref - spouts[..., 0:2]) - kd * spouts[..., 3:5]
        acc_w = ka * (w[..., None] - spouts[..., 2:3]) - kw * spouts[..., 5:6]
        acc = torch.cat([acc_xz, acc_w], -1)
        a = 2.0 * (acc - self.acc_lo) / (self.acc_hi - self.acc_lo) - 1.0
        f = 2.0 * flux.clamp(0.0, 1.0)[..., None] - 1.0
        return torch.cat([a.clamp(-1.0, 1.0), f], -1).reshape(spouts.shape[0], -1)


class ZeroFluxPolicy(TensorDictModuleBase):
    """The constant action of no control: zero spout accelerations and flux -1 (no water), whatever the input.

    The reference a controller is paired with: what the balls do on their own.
    """

    in_keys = ["spouts"]
    out_keys = ["action"]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        spouts = tensordict.get("spouts")
        B, S = spouts.shape[0], spouts.shape[1]
        action = torch.zeros(B, S, 4, dtype=torch.float32, device=spouts.device)
        action[..., 3] = -1.0
        tensordict.set("action", action.reshape(B, S * 4))
        return tensordict

    @classmethod
    def from_env(cls, env) -> "ZeroFluxPolicy":
        return cls()


class ScriptedBalancePolicy(_SpoutController):
    """Balance3D's baseline: each spout keeps bouncing the balls of its half of the region up to their targets.

    Two spouts, three balls: a spout cannot hold two balls at once, so it
    *bounces* them: it sends a ball up toward an apex above its target, and
    while that ball is in flight it serves the other. Per scene and control
    step:

    1. **Assignment** (stateless, from the observation): the region's x is
       split at the middle of the spouts' range; spout 0 serves the left
       half, spout 1 the right (a spout with an empty half helps with the
       balls the other does not serve). Among its balls a spout picks the
       most urgent, the one lowest ``horizon`` seconds ahead (ballistic with
       Earth's g: y + v_y T - g T^2 / 2), plus ``hysteresis`` times its x
       distance from the nozzle, so a spout finishes a launch rather than
       swinging between two balls of about the same height.
    2. **Position**: the jet is aimed to steer the ball toward its target's
       x-z (:meth:`~_SpoutController.steer`).
    3. **Flux** (velocity law toward an apex): the ball should rise at
       v* = sqrt(2 g (y* + ``apex`` - y)) while below its apex, so
       f = f0 + kv (v* - v_y) + kp (y* - y), clipped to [0, 1], where y* is
       the ball's target height.

    The score counts the steps until the first ball leaves the region.

    Args:
        gains: (f0, kv, kp) of the flux law (1, s/m, 1/m).
        apex: metres above the target the launched ball should reach.
        horizon: seconds ahead of the urgency prediction.
        hysteresis: metres of predicted height per metre of nozzle-to-ball distance.
        (the rest: see :class:`_SpoutController`).
    """

    in_keys = ["spouts", "balls", "ball_mask", "ball_target"]

    def __init__(self, acceleration_bounds, position_bounds, control_dt: float, nozzle_height: float, *,
                 gains=(0.45, 0.6, 1.0), apex: float = 0.08, horizon: float = 0.25, hysteresis: float = 0.3,
                 **kwargs):
        super().__init__(acceleration_bounds, position_bounds, control_dt, nozzle_height, **kwargs)
        self.gains = tuple(float(g) for g in gains)
        if len(self.gains) != 3 or min(self.gains) < 0:
            raise ValueError(f"gains must be three numbers >= 0 (f0, kv, kp); got {gains!r}")
        if not (apex >= 0 and horizon >= 0 and hysteresis >= 0):
            raise ValueError(f"apex, horizon and hysteresis must be >= 0; got {apex!r}, {horizon!r}, {hysteresis!r}")
        self.apex, self.horizon, self.hysteresis = float(apex), float(horizon), float(hysteresis)

    def assign(self, spouts: torch.Tensor, balls: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """(B, 2) slot each spout serves at this step (see the class)."""
        B, N = mask.shape
        S = spouts.shape[1]
        mid = 0.5 * float(self.pos_lo[0] + self.pos_hi[0])
        left = balls[..., 0] < mid
        members = torch.stack([left & mask, ~left & mask], 1)  # (B, S, N)
        T = self.horizon
        low = balls[..., 1] + balls[..., 8] * T - 0.5 * NOMINAL_GRAVITY * T * T  # (B, N) predicted height
        score = low[:, None, :] + self.hysteresis * (spouts[..., 0:1] - balls[:, None, :, 0]).abs()  # (B, S, N)
        chosen = score.masked_fill(~members, float("inf")).argmin(-1)  # (B, S)
        empty = ~members.any(-1)  # (B, S)
        for s in range(S):  # an idle spout takes the most urgent ball the other does not serve
            other = chosen[:, 1 - s]
            free = mask & (torch.arange(N)[None, :] != other[:, None])
            free = torch.where(free.any(-1, keepdim=True), free, mask)
            help_ = score[:, s].masked_fill(~free, float("inf")).argmin(-1)
            chosen[:, s] = torch.where(empty[:, s], help_, chosen[:, s])
        return chosen

    def hold(self, spouts, balls, chosen, target_xz, target_y):
        """(B, S * 4) action: each spout steers its chosen ball toward ``target_xz``, flux toward its apex."""
        B = balls.shape[0]
        rows = torch.arange(B)[:, None]
        ball = balls[rows, chosen]  # (B, S, 13)
        nozzle, angle = self.steer(ball, target_xz)
        f0, kv, kp = self.gains
        rise = (2.0 * NOMINAL_GRAVITY * (target_y + self.apex - ball[..., 1]).clamp(min=0.0)).sqrt()
        flux = f0 + kv * (rise - ball[..., 8]) + kp * (target_y - ball[..., 1])
        return self.spout_action(spouts, nozzle, flux, angle)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        _check_batch(self, tensordict)
        spouts = tensordict.get("spouts").float()
        balls = tensordict.get("balls").float()
        target = tensordict.get("ball_target").float()
        chosen = self.assign(spouts, balls, tensordict.get("ball_mask").bool())
        rows = torch.arange(balls.shape[0])[:, None]
        t = target[rows, chosen]  # (B, S, 3)
        tensordict.set("action", self.hold(spouts, balls, chosen, t[..., [0, 2]], t[..., 1]))
        return tensordict


class ScriptedJugglePolicy(ScriptedBalancePolicy):
    """Juggle3D's baseline: Balance3D's controller on targets that carry the two swapped balls past each other.

    The third ball's target is its start target. The swapped pair's targets
    move along a schedule: still for ``wait`` steps, then over ``travel``
    steps each ball's target goes linearly from its start target to its
    partner's, while their z targets part by ``+- depth sin(pi s)`` (s
    the fraction of the travel done), so the balls pass each other one
    in front of the other instead of colliding; after the travel the
    targets are the swapped ones (``swap_targets``) and the controller
    balances there. Read from the tensordict: ``start_target``, ``swap``
    (ranks; rank 0 the smallest start-target x) and ``step_count``.

    Args:
        wait, travel: control steps before the swap starts and that it lasts.
        depth: half the z separation of the two balls mid-swap (m).
        (the rest: see :class:`ScriptedBalancePolicy`).
    """

    in_keys = ["spouts", "balls", "ball_mask", "start_target", "swap", "step_count"]

    def __init__(self, acceleration_bounds, position_bounds, control_dt: float, nozzle_height: float, *,
                 wait: int = 20, travel: int = 120, depth: float = 0.1, **kwargs):
        super().__init__(acceleration_bounds, position_bounds, control_dt, nozzle_height, **kwargs)
        if int(wait) < 0 or int(travel) < 1 or not depth >= 0:
            raise ValueError(f"wait must be >= 0 steps, travel >= 1 step and depth >= 0 m; got {wait!r}, {travel!r}, "
                             f"{depth!r}")
        self.wait, self.travel, self.depth = int(wait), int(travel), float(depth)

    def scheduled_targets(self, start: torch.Tensor, swap: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
        """(B, N, 3) targets at ``step``: the swapped pair part in z and exchange their x (see the class)."""
        B = start.shape[0]
        rows = torch.arange(B)
        slots = swap_slots(start, swap)
        a, b = slots[:, 0], slots[:, 1]
        s = ((step.reshape(B).float() - self.wait) / self.travel).clamp(0.0, 1.0)
        target = start.clone()
        pa, pb = start[rows, a], start[rows, b]
        target[rows, a] = pa + s[:, None] * (pb - pa)
        target[rows, b] = pb + s[:, None] * (pa - pb)
        dz = self.depth * torch.sin(math.pi * s)
        target[rows, a, 2] = start[rows, a, 2] + dz
        target[rows, b, 2] = start[rows, b, 2] - dz
        return target

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        _check_batch(self, tensordict)
        spouts = tensordict.get("spouts").float()
        balls = tensordict.get("balls").float()
        step = tensordict.get("step_count")
        target = self.scheduled_targets(tensordict.get("start_target").float(), tensordict.get("swap").long(), step)
        chosen = self.assign(spouts, balls, tensordict.get("ball_mask").bool())
        rows = torch.arange(balls.shape[0])[:, None]
        t = target[rows, chosen]
        tensordict.set("action", self.hold(spouts, balls, chosen, t[..., [0, 2]], t[..., 1]))
        return tensordict


class ScriptedMusicPolicy(_SpoutController):
    """MusicPlayer3D's baseline: the spout nearer the note's key carries the target ball there and launches it.

    Per scene and control step, with i the note's target ball (``target_ball``),
    x_k its key's x (``note_x``) and t* its time (``note_time``):

    * The *carrier* (the spout nearer x_k) steers ball i toward the key's x
      (:meth:`~_SpoutController.steer`; for the outer keys, beyond the
      nozzles' range, it tilts) and holds it at ``hold_height`` until
      ``lead`` seconds before t*, then raises the height reference to the
      keys' bottom face: f = f0 + kp (y_ref - y) - kd v_y, clipped to [0, 1].
    * The other spout goes to its end of the range and sends no water: the
      other balls drop onto the strainer, away from the keys.
    * With no note in force (the script over) both spouts send no water.

    Args:
        key_height: y of the keys' bottom face (m; ``env.key_bottom``).
        hold_height: y the target ball waits at (m).
        lead: seconds before t* the launch begins.
        gains: (f0, kp, kd) of the flux law.
        (the rest: see :class:`_SpoutController`).
    """

    in_keys = ["spouts", "balls", "ball_mask", "target_ball", "note_x", "note_time", "time"]

    def __init__(self, acceleration_bounds, position_bounds, control_dt: float, nozzle_height: float, *,
                 key_height: float, hold_height: float = 0.45, lead: float = 0.35, gains=(0.45, 4.0, 0.8),
                 **kwargs):
        super().__init__(acceleration_bounds, position_bounds, control_dt, nozzle_height, **kwargs)
        if not key_height > hold_height > nozzle_height:
            raise ValueError(f"need key_height > hold_height > nozzle_height (m); got {key_height!r}, "
                             f"{hold_height!r}, {nozzle_height!r}")
        self.key_height, self.hold_height, self.lead = float(key_height), float(hold_height), float(lead)
        self.gains = tuple(float(g) for g in gains)
        if len(self.gains) != 3 or min(self.gains) < 0:
            raise ValueError(f"gains must be three numbers >= 0 (f0, kp, kd); got {gains!r}")

    @classmethod
    def from_env(cls, env, **kwargs):
        base = getattr(env, "base_env", env)
        return super().from_env(env, key_height=float(base.key_bottom), **kwargs)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        _check_batch(self, tensordict)
        spouts = tensordict.get("spouts").float()
        balls = tensordict.get("balls").float()
        B, S = spouts.shape[0], spouts.shape[1]
        rows = torch.arange(B)
        target = tensordict.get("target_ball").reshape(B).long()
        active = target >= 0
        key_x = tensordict.get("note_x").reshape(B).float()
        ball = balls[rows, target.clamp(min=0)]  # (B, 13)
        carrier = (spouts[..., 0] - key_x[:, None]).abs().argmin(-1)  # (B,)
        goal = torch.stack([key_x, ball[:, 2]], -1)  # the key spans the box's depth: only x matters
        nozzle, angle = self.steer(ball, goal)
        launch = tensordict.get("time").reshape(B) >= tensordict.get("note_time").reshape(B) - self.lead
        y_ref = torch.where(launch, torch.full_like(key_x, self.key_height), torch.full_like(key_x, self.hold_height))
        f0, kp, kd = self.gains
        flux_c = (f0 + kp * (y_ref - ball[:, 1]) - kd * ball[:, 8]) * active
        # the idle spout parks at the end of the range away from the key, pointing up
        far = torch.where(key_x > 0.5 * float(self.pos_lo[0] + self.pos_hi[0]), self.pos_lo[0], self.pos_hi[0])
        park = torch.stack([far, torch.full_like(far, 0.5 * float(self.pos_lo[1] + self.pos_hi[1]))], -1)
        is_carrier = torch.arange(S)[None, :] == carrier[:, None]  # (B, S)
        ref = torch.where(is_carrier[..., None], nozzle[:, None, :], park[:, None, :])
        w = torch.where(is_carrier, angle[:, None], torch.full((B, S), UP))
        flux = torch.where(is_carrier, flux_c[:, None], torch.zeros(B, S))
        tensordict.set("action", self.spout_action(spouts, ref, flux, w))
        return tensordict


#: The hand-designed controller of each 3D benchmark, by env class name.
SCRIPTED_3D = {"Balance3D": ScriptedBalancePolicy, "Juggle3D": ScriptedJugglePolicy,
               "MusicPlayer3D": ScriptedMusicPolicy}
