"""A hand-designed scoop: approach a ball, dip beside it, slide under it, lift, hold.

This is the "manually designed" controller of the paper's Table 6, written as a
batched PD controller on the spoon's pose. It reads only the simulator state
(ball and spoon rows), so the env layer can wrap it as a policy.
"""
from __future__ import annotations

import torch

APPROACH, DIP, SLIDE, LIFT, HOLD = range(5)
PHASE_NAMES = ("approach", "dip", "slide", "lift", "hold")


class ScriptedScoop:
    """Batched state machine that scoops one ball per scene.

    Args:
        batch_size: scenes.
        water_level: height of the free surface (the pool's top): a float or
            a (B,) tensor (scenes of different resolutions differ slightly).
        floor: height of the tank floor (inside the walls), float or (B,).
        prefer_floating: pick the ball highest in the water first (a floating
            one, which the spoon can get under) before the nearest in x.
        speeds: top speeds of the approach, dip, slide and lift phases.
        pair_span: a second floating ball within this many spoon widths of
            the target is scooped in the same pass (0 disables pairing).
        accel_bounds: (low, high) acceleration per axis (x, y, angle).
        kp, kd: PD gains on position and velocity.
        hold_height: how far above the water the spoon lifts the ball.
        tolerance: distance at which a waypoint counts as reached.
    """

    def __init__(
        self,
        batch_size: int,
        water_level: float,
        floor: float,
        accel_bounds=((-50.0, -50.0, -150.0), (50.0, 50.0, 150.0)),
        kp: float = 120.0,
        kd: float = 22.0,
        hold_height: float = 0.22,
        tolerance: float = 0.02,
        target: torch.Tensor | None = None,
        prefer_floating: bool = True,
        speeds: tuple[float, float, float, float] = (3.0, 1.5, 0.5, 1.0),
        pair_span: float = 0.55,
    ):
        self.B = batch_size
        self.water_level = torch.as_tensor(water_level, dtype=torch.float32).expand(batch_size).clone()
        self.floor = torch.as_tensor(floor, dtype=torch.float32).expand(batch_size).clone()
        self.prefer_floating = prefer_floating
        self.speeds = tuple(float(v) for v in speeds)
        self.lo = torch.tensor(accel_bounds[0], dtype=torch.float32)
        self.hi = torch.tensor(accel_bounds[1], dtype=torch.float32)
        self.kp, self.kd = kp, kd
        self.hold_height = hold_height
        self.tol = tolerance
        self.phase = torch.zeros(batch_size, dtype=torch.long)
        self.target = torch.full((batch_size,), -1, dtype=torch.long) if target is None else target.clone().long()
        self.side = torch.ones(batch_size)
        self.stall = torch.zeros(batch_size, dtype=torch.long)
        self.partner = torch.full((batch_size,), -1, dtype=torch.long)
        self.pair_span = pair_span
        self._width = torch.full((batch_size,), 0.2)
        self.anchor = torch.zeros(batch_size, 2)

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Restart the flagged scenes (all by default) from the approach phase."""
        m = torch.ones(self.B, dtype=torch.bool) if mask is None else mask.reshape(-1).bool()
        self.phase[m] = APPROACH
        self.target[m] = -1
        self.partner[m] = -1
        self.stall[m] = 0

    def _choose(self, balls, mask, spoon, choose, radius=None):
        """Pick the ball nearest the spoon in x among those present (floating ones first)."""
        dx = (balls[..., 0] - spoon[:, None, 0]).abs()
        if self.prefer_floating and radius is not None:
            # a ball whose top is near the surface floats: the spoon can slide under it
            floating = balls[..., 1] + radius > self.water_level[:, None] - 0.02
            dx = dx + 10.0 * (~floating).float()
        dx = torch.where(mask, dx, torch.full_like(dx, 1e9))
        best = dx.argmin(-1)
        self.target = torch.where(choose, best, self.target)
        # a second floating ball close enough to share the bowl is scooped in the same pass
        rows = torch.arange(self.B)
        bx = balls[rows, best, 0]
        gap = (balls[..., 0] - bx[:, None]).abs()
        ok = mask & (dx < 10.0) & (gap > 0) & (gap < self.pair_span * self._width[:, None])
        ok[rows, best] = False
        gap = torch.where(ok, gap, torch.full_like(gap, 1e9))
        partner = torch.where(ok.any(-1), gap.argmin(-1), torch.full_like(best, -1))
        self.partner = torch.where(choose, partner, self.partner)

    def __call__(self, balls: torch.Tensor, ball_mask: torch.Tensor, ball_radius: torch.Tensor,
                 spoon: torch.Tensor, spoon_shape: torch.Tensor) -> torch.Tensor:
        """(B, 3) spoon accelerations for the current state (see SimState2D for the inputs)."""
        B = self.B
        choose = (self.target < 0) & ball_mask.any(-1)
        self._width = spoon_shape[:, 0]
        if choose.any():
            self._choose(balls, ball_mask, spoon, choose, ball_radius)
        idx = self.target.clamp_min(0)
        rows = torch.arange(B)
        bxy = balls[rows, idx, :2]
        r = ball_radius[rows, idx]
        paired = self.partner >= 0
        pxy = torch.where(paired[:, None], balls[rows, self.partner.clamp_min(0), :2], bxy)
        centre_x = 0.5 * (bxy[:, 0] + pxy[:, 0])
        w, h, t = spoon_shape[:, 0], spoon_shape[:, 1], spoon_shape[:, 4]
        pos, vel = spoon[:, :2], spoon[:, 3:5]
        # come from the side with more room (with a pair: from the target's outer side)
        room_side = torch.where(bxy[:, 0] > 0.5, -1.0, 1.0)
        pair_side = torch.where(bxy[:, 0] >= pxy[:, 0], 1.0, -1.0)
        self.side = torch.where(self.phase == APPROACH, torch.where(paired, pair_side, room_side), self.side)
        offset_x = bxy[:, 0] + self.side * (0.5 * w + r + h + 0.02)
        y_above = self.water_level + 0.08
        y_low = torch.maximum(torch.minimum(bxy[:, 1], pxy[:, 1]) - r - h - 0.05, self.floor + 0.5 * t + 0.015)
        y_hold = self.water_level + self.hold_height
        goal = torch.stack([offset_x, y_above], -1)
        goal = torch.where((self.phase == DIP)[:, None], torch.stack([offset_x, y_low], -1), goal)
        goal = torch.where((self.phase == SLIDE)[:, None], torch.stack([centre_x, y_low], -1), goal)
        lift_goal = torch.stack([self.anchor[:, 0], y_hold], -1)
        goal = torch.where(((self.phase == LIFT) | (self.phase == HOLD))[:, None], lift_goal, goal)
        err = (goal - pos).norm(dim=-1)
        reached = (err < self.tol) & (vel.norm(dim=-1) < 0.5)
        # the dip's x follows a bobbing ball: reaching its depth next to the ball is enough
        dipped = (self.phase == DIP) & ((goal[:, 1] - pos[:, 1]).abs() < self.tol) & ((goal[:, 0] - pos[:, 0]).abs() < 0.05)
        reached |= dipped
        slide_done = (self.phase == SLIDE) & ((pos[:, 0] - centre_x).abs() < 0.2 * w)
        # a waypoint the spoon cannot reach (the tank stops it short of the floor, or a ball
        # is in the way) counts as reached once the spoon has stalled for a few steps
        stalled = (vel.norm(dim=-1) < 0.05) & (err < 0.1)
        self.stall = torch.where(stalled, self.stall + 1, torch.zeros_like(self.stall))
        reached |= self.stall >= 6
        advance = ((self.phase == APPROACH) | (self.phase == DIP) | (self.phase == LIFT)) & reached
        advance |= slide_done
        self.anchor = torch.where((slide_done)[:, None], pos, self.anchor)
        self.phase = torch.where(advance, (self.phase + 1).clamp_max(HOLD), self.phase)
        self.stall = torch.where(advance, torch.zeros_like(self.stall), self.stall)
        # velocity-limited PD: slow near the ball so the spoon's wake does not push it away
        v_approach, v_dip, v_slide, v_lift = self.speeds
        vmax = torch.full((B,), v_approach)
        vmax = torch.where(self.phase == DIP, torch.full((B,), v_dip), vmax)
        vmax = torch.where(self.phase == SLIDE, torch.full((B,), v_slide), vmax)
        vmax = torch.where(self.phase == LIFT, torch.full((B,), v_lift), vmax)
        v_des = (self.kp / self.kd) * (goal - pos)
        v_des = v_des * (vmax / v_des.norm(dim=-1).clamp_min(1e-9)).clamp(max=1.0)[:, None]
        acc_xy = self.kd * (v_des - vel)
        acc_w = self.kp * (0.0 - spoon[:, 2]) - self.kd * spoon[:, 5]
        cmd = torch.cat([acc_xy, acc_w[:, None]], -1)
        return torch.maximum(torch.minimum(cmd, self.hi), self.lo)

    def from_state(self, state) -> torch.Tensor:
        """Command from a SimState2D."""
        return self(state.balls, state.ball_mask, state.ball_radius, state.spoon, state.spoon_shape)
