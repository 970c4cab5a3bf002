"""A hand-designed scoop: approach a ball, dip beside it, slide under it, lift, hold.

This is the "manually designed" controller of the paper's Table 6, written as a
batched velocity-limited PD controller on the spoon's pose. It reads only the
simulator state (ball and spoon rows, ball radii, spoon shape, pool box), so
the env layer can wrap it as a policy.

Phases, per scene:

* approach: fly above the water to beside the target, on the side where the
  dip lands inside the tank and not on another floating ball. The target is
  the nearest floating ball (one a bowl can get under); a floating neighbour
  close enough to share the bowl is scooped with it.
* dip: go straight down to a depth (fixed when the dip starts) that puts the
  rim below the ball's bottom, so the bowl can pass under it.
* slide: move sideways, slowly, until the bowl is under the ball (or pair).
* lift: rise back through the surface. Below the surface the bowl also moves
  with the ball(s) (their x velocity is fed forward), since the flow the
  spoon makes carries them; while the bowl crosses the surface the lift is
  slow, since a fast one raises a dome of water whose run-off over the rim
  washes the ball(s) out.
* hold: keep the bowl above the water until the episode ends.

The dip and the slide have step limits, and a waypoint the spoon cannot
reach (the tank's floor, a ball in the way) counts as reached once it
stalls, so an episode's 150 steps are not spent in one phase.
"""
from __future__ import annotations

import torch

APPROACH, DIP, SLIDE, LIFT, HOLD = range(5)
PHASE_NAMES = ("approach", "dip", "slide", "lift", "hold")


class ScriptedScoop:
    """Batched state machine that scoops one ball (or a close pair) per scene.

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
        kp, kd: PD gains of the spoon's angle; kd also turns a velocity error into an acceleration.
        position_gain: desired speed per unit distance to the waypoint (1/s), capped by ``speeds``.
        hold_height: how far above the water the spoon lifts the ball.
        tolerance: distance at which a waypoint counts as reached.
        phase_steps: the most control steps the dip and the slide may take
            before the controller moves on (an episode has only 150).
        surface_speed: top lift speed while the bowl crosses the free surface
            (from its rim just under the water until its base is out): a fast
            lift there raises a dome of water whose run-off over the rim
            carries the ball(s) away.
        choice_bins: how a target choice in [-1, 1] (see ``__call__``) maps to
            a rank: values <= 0 keep the nearest ball, (0, 1] is cut into this
            many bins, bin k picking the k-th ball in the choice order.
        prefer_pairs: target a floating ball that has a partner within
            ``pair_span`` before a nearer single one (two balls per pass). Off
            by default: on the tuning subset the longer trip to a far pair
            lost a ball more often than the pair gained one.
        aim_span: how far from its target ball an aim point (``aim_x`` in
            ``__call__``) may put the bowl's centre, as a fraction of the bowl's
            width (0.3: the target stays inside a bowl 3.3 ball radii wide).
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
        speeds: tuple[float, float, float, float] = (3.0, 1.5, 0.5, 1.5),
        pair_span: float = 0.55,
        phase_steps: tuple[int, int] = (30, 45),
        position_gain: float = 10.0,
        surface_speed: float = 0.4,
        prefer_pairs: bool = False,
        choice_bins: int = 4,
        aim_span: float = 0.3,
    ):
        self.B = batch_size
        self.water_level = torch.as_tensor(water_level, dtype=torch.float32).expand(batch_size).clone()
        self.floor = torch.as_tensor(floor, dtype=torch.float32).expand(batch_size).clone()
        self.prefer_floating = prefer_floating
        self.speeds = tuple(float(v) for v in speeds)
        self.lo = torch.tensor(accel_bounds[0], dtype=torch.float32)
        self.hi = torch.tensor(accel_bounds[1], dtype=torch.float32)
        self.kp, self.kd = kp, kd
        self.position_gain = float(position_gain)
        self.surface_speed = float(surface_speed)
        self.prefer_pairs = bool(prefer_pairs)
        if not isinstance(choice_bins, int) or choice_bins < 1:
            raise ValueError(f"choice_bins must be an int >= 1; got {choice_bins!r}")
        self.choice_bins = choice_bins
        if not 0.0 <= float(aim_span) <= 0.5:
            raise ValueError(f"aim_span must be in [0, 0.5] (a fraction of the bowl's width); got {aim_span!r}")
        self.aim_span = float(aim_span)
        self.hold_height = hold_height
        self.tol = tolerance
        self.phase = torch.zeros(batch_size, dtype=torch.long)
        self.target = torch.full((batch_size,), -1, dtype=torch.long) if target is None else target.clone().long()
        self.side = torch.ones(batch_size)
        self.stall = torch.zeros(batch_size, dtype=torch.long)
        self.partner = torch.full((batch_size,), -1, dtype=torch.long)
        self.aim_offset = torch.zeros(batch_size)  # the bowl's centre relative to the target ball (x)
        self.pair_span = pair_span
        self._width = torch.full((batch_size,), 0.2)
        self.anchor = torch.zeros(batch_size, 2)
        self.origin_x = torch.zeros(batch_size)  # the spoon's x when the target was first chosen
        self.dip = torch.zeros(batch_size, 2)
        self.hold_x = torch.zeros(batch_size)
        self.phase_steps = torch.zeros(batch_size, dtype=torch.long)
        self.dip_steps, self.slide_steps = int(phase_steps[0]), int(phase_steps[1])

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Restart the flagged scenes (all by default) from the approach phase."""
        m = torch.ones(self.B, dtype=torch.bool) if mask is None else mask.reshape(-1).bool()
        self.phase[m] = APPROACH
        self.target[m] = -1
        self.partner[m] = -1
        self.aim_offset[m] = 0.0
        self.stall[m] = 0
        self.phase_steps[m] = 0

    def _choose(self, balls, mask, spoon_x, choose, radius=None, rank=None):
        """Pick the ball nearest ``spoon_x`` among those present (floating ones first, pairs first).

        ``rank`` (B,) picks the rank-th candidate in that order instead of the
        first (0: the nearest), capped at the last floating ball (the last
        present one when none floats).
        """
        dx = (balls[..., 0] - spoon_x[:, None]).abs()
        if self.prefer_floating and radius is not None:
            # a ball whose top is near the surface floats: the spoon can slide under it
            floating = self._floating(balls, radius)
            dx = dx + 10.0 * (~floating).float()
            if self.prefer_pairs and self.pair_span > 0:
                # a floating ball with a floating neighbour close enough to share the bowl is worth two
                both = mask & floating
                x = balls[..., 0]
                gap = (x[:, :, None] - x[:, None, :]).abs()
                near = both[:, :, None] & both[:, None, :] & (gap < self.pair_span * self._width[:, None, None])
                near &= ~torch.eye(balls.shape[1], dtype=torch.bool)[None]
                dx = dx - 1.0 * near.any(-1).float()
        dx = torch.where(mask, dx, torch.full_like(dx, 1e9))
        best = dx.argmin(-1)
        if rank is not None:
            floating_count = (dx < 9.0).sum(-1)
            candidates = torch.where(floating_count > 0, floating_count, mask.sum(-1)).clamp_min(1)
            order = dx.argsort(dim=-1, stable=True)
            pick = torch.minimum(rank.clamp_min(0), candidates - 1)
            best = order.gather(1, pick[:, None])[:, 0]
        self.target = torch.where(choose, best, self.target)
        self.aim_offset = torch.where(choose, torch.zeros_like(self.aim_offset), self.aim_offset)
        # a second floating ball close enough to share the bowl is scooped in the same pass
        rows = torch.arange(self.B)
        bx = balls[rows, best, 0]
        gap = (balls[..., 0] - bx[:, None]).abs()
        ok = mask & (dx < 9.0) & (gap > 0) & (gap < self.pair_span * self._width[:, None])
        ok[rows, best] = False
        gap = torch.where(ok, gap, torch.full_like(gap, 1e9))
        partner = torch.where(ok.any(-1), gap.argmin(-1), torch.full_like(best, -1))
        self.partner = torch.where(choose, partner, self.partner)

    def _floating(self, balls, radius):
        """(B, N) bool: the ball's top is near the surface, so a bowl can get under it."""
        return balls[..., 1] + radius > self.water_level[:, None] - 0.02

    def _aim(self, balls, mask, radius, aim_x, which):
        """Aim the scoop at the point ``aim_x`` (B,) in the scenes ``which``: target the floating ball
        nearest it (the nearest present one when none floats) and centre the bowl at ``aim_x``, at most
        ``aim_span`` bowl widths from that ball, relative to it (so the aim follows the ball as it drifts).
        No partner is taken along: an aim between two balls is how a pair is scooped."""
        dx = (balls[..., 0] - aim_x[:, None]).abs() + 10.0 * (~self._floating(balls, radius)).float()
        dx = torch.where(mask, dx, torch.full_like(dx, 1e9))
        best = dx.argmin(-1)
        bx = balls[torch.arange(self.B), best, 0]
        span = self.aim_span * self._width
        offset = torch.maximum(torch.minimum(aim_x - bx, span), -span)
        self.target = torch.where(which, best, self.target)
        self.partner = torch.where(which, torch.full_like(self.partner, -1), self.partner)
        self.aim_offset = torch.where(which, offset, self.aim_offset)

    @staticmethod
    def _outside_tank(x, width):
        """(B,) bool: a bowl of ``width`` centred at ``x`` would reach into the tank's walls."""
        return (x - 0.5 * width < 0.04) | (x + 0.5 * width > 0.96)

    def _clear_side(self, balls, mask, radius, bxy, reach, width):
        """(B,) +1 or -1: the side of the target where the spoon can dip without hitting a floating ball."""
        near_surface = balls[..., 1] + radius > self.water_level[:, None] - 0.05
        others = mask & near_surface & ((balls[..., 0] - bxy[:, None, 0]).abs() > 1e-6)
        cost = []
        for s in (1.0, -1.0):
            x = bxy[:, 0] + s * reach
            outside = self._outside_tank(x, width).float()
            blocked = (others & ((balls[..., 0] - x[:, None]).abs() < 0.5 * width[:, None] + radius + 0.01)).sum(-1).float()
            cost.append(10.0 * outside + blocked + 0.01 * (x - 0.5).abs())
        return torch.where(cost[0] <= cost[1], 1.0, -1.0)

    def choice_rank(self, choice: torch.Tensor) -> torch.Tensor:
        """(B,) ranks of target choices in [-1, 1]: 0 for values <= 0, then ``choice_bins`` bins up to 1."""
        c = choice.reshape(self.B).float().clamp(0.0, 1.0)
        return torch.where(c > 0, (c * self.choice_bins).ceil().long() - 1, torch.zeros_like(c, dtype=torch.long))

    def __call__(self, balls: torch.Tensor, ball_mask: torch.Tensor, ball_radius: torch.Tensor,
                 spoon: torch.Tensor, spoon_shape: torch.Tensor, retarget: torch.Tensor | None = None,
                 aim_x: torch.Tensor | None = None, aim_mask: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 3) spoon accelerations for the current state (see SimState2D for the inputs).

        ``retarget`` (B,) long, optional: scenes with a value >= 0 that are
        still approaching switch their target to that rank in the choice order
        (nearest to where the spoon was when the target was first chosen,
        floating balls first; :meth:`choice_rank` maps a choice in [-1, 1] to
        one). -1 keeps the current target. A learner can so pick which ball
        the scoop goes for, while the scoop itself stays scripted.

        ``aim_x`` (B,) float with ``aim_mask`` (B,) bool, optional: the flagged
        scenes that are still approaching aim the scoop at that x instead
        (:meth:`_aim`): the floating ball nearest it, with the bowl centred at
        the point (within ``aim_span``), so an aim between two balls scoops
        both. Unlike a rank, an aim names a place, not one of the balls the
        caller passed in ``ball_mask``.
        """
        B = self.B
        choose = (self.target < 0) & ball_mask.any(-1)
        self._width = spoon_shape[:, 0]
        if choose.any():
            self.origin_x = torch.where(choose, spoon[:, 0], self.origin_x)
            self._choose(balls, ball_mask, spoon[:, 0], choose, ball_radius)
        if retarget is not None:
            switch = (retarget.reshape(B) >= 0) & (self.phase == APPROACH) & ball_mask.any(-1)
            if switch.any():
                self._choose(balls, ball_mask, self.origin_x, switch, ball_radius, rank=retarget.reshape(B).long())
        if aim_x is not None:
            which = torch.ones(B, dtype=torch.bool) if aim_mask is None else aim_mask.reshape(B).bool()
            which = which & (self.phase == APPROACH) & ball_mask.any(-1)
            if which.any():
                self._aim(balls, ball_mask, ball_radius, aim_x.reshape(B).float(), which)
        idx = self.target.clamp_min(0)
        rows = torch.arange(B)
        bxy = balls[rows, idx, :2]
        r = ball_radius[rows, idx]
        paired = self.partner >= 0
        pxy = torch.where(paired[:, None], balls[rows, self.partner.clamp_min(0), :2], bxy)
        # a pair that drifts apart no longer fits the bowl: keep only the target
        split = paired & ((pxy[:, 0] - bxy[:, 0]).abs() > 0.7 * spoon_shape[:, 0])
        self.partner = torch.where(split, torch.full_like(self.partner, -1), self.partner)
        paired = paired & ~split
        pxy = torch.where(paired[:, None], pxy, bxy)
        centre_x = 0.5 * (bxy[:, 0] + pxy[:, 0]) + self.aim_offset
        w, h, t = spoon_shape[:, 0], spoon_shape[:, 1], spoon_shape[:, 4]
        pos, vel = spoon[:, :2], spoon[:, 3:5]
        # the ball(s)' x velocity, fed forward while the bowl is under them
        ball_vx = balls[rows, idx, 3]
        ball_vx = torch.where(paired, 0.5 * (ball_vx + balls[rows, self.partner.clamp_min(0), 3]), ball_vx)
        # dip on the side that is clear: inside the tank and not on top of another floating ball
        # (with a pair: the target's outer side)
        reach = 0.5 * w + r + h + 0.02
        side = self._clear_side(balls, ball_mask, ball_radius, bxy, reach, w)
        pair_side = torch.where(bxy[:, 0] >= pxy[:, 0], 1.0, -1.0)
        # an aim off the target's centre points at a partner: dip on the target's other side, as for a pair
        # (unless that side is outside the tank)
        aim_side = torch.where(self.aim_offset > 0, -1.0, 1.0)
        aim_dip = bxy[:, 0] + aim_side * reach
        aimed = (self.aim_offset.abs() > 0.005) & ~self._outside_tank(aim_dip, w)
        side = torch.where(aimed, aim_side, side)
        self.side = torch.where(self.phase == APPROACH, torch.where(paired, pair_side, side), self.side)
        offset_x = bxy[:, 0] + self.side * reach
        y_above = self.water_level + 0.08
        # the dip's depth: the rim just below a floating ball's bottom (or below a sunk ball's
        # centre), fixed when the dip starts so the spoon does not chase a ball its wave pushes down
        y_low = torch.minimum(self.water_level - 2.0 * r - h - 0.03, torch.minimum(bxy[:, 1], pxy[:, 1]) - r - h - 0.03)
        y_low = torch.maximum(y_low, self.floor + 0.5 * t + 0.015)
        start_dip = self.phase == APPROACH
        self.dip = torch.where(start_dip[:, None], torch.stack([offset_x, y_low], -1), self.dip)
        y_low = torch.where(start_dip, y_low, self.dip[:, 1])
        y_hold = self.water_level + self.hold_height
        goal = torch.stack([offset_x, y_above], -1)
        goal = torch.where((self.phase == DIP)[:, None], self.dip, goal)
        goal = torch.where((self.phase == SLIDE)[:, None], torch.stack([centre_x, y_low], -1), goal)
        # the bowl follows the ball(s) up, so water draining over the rim does not wash them out
        # and, out of the water, keeps the bowl under a ball that floats on the water it carries
        # (at low gravity that water drains slowly), within half a bowl of where it left the surface
        lift_x = torch.where(pos[:, 1] < self.water_level + h, centre_x,
                             torch.minimum(torch.maximum(centre_x, self.anchor[:, 0] - 0.5 * w), self.anchor[:, 0] + 0.5 * w))
        # during the lift only: the hold keeps the x where the lift ended, so the spoon settles
        lifting = self.phase == LIFT
        self.anchor = torch.where((lifting & (pos[:, 1] < self.water_level + h))[:, None],
                                  torch.stack([lift_x, pos[:, 1]], -1), self.anchor)
        self.hold_x = torch.where(lifting, lift_x, self.hold_x)
        lift_goal = torch.stack([torch.where(lifting, lift_x, self.hold_x), y_hold], -1)
        goal = torch.where(((self.phase == LIFT) | (self.phase == HOLD))[:, None], lift_goal, goal)
        err = (goal - pos).norm(dim=-1)
        reached = (err < self.tol) & (vel.norm(dim=-1) < 0.5)
        # reaching the dip's depth near its x is enough; so is running out of time for the phase
        dipped = (self.phase == DIP) & ((goal[:, 1] - pos[:, 1]).abs() < self.tol) & ((goal[:, 0] - pos[:, 0]).abs() < 0.05)
        reached |= dipped | ((self.phase == DIP) & (self.phase_steps >= self.dip_steps))
        slide_done = (self.phase == SLIDE) & (((pos[:, 0] - centre_x).abs() < 0.2 * w) | (self.phase_steps >= self.slide_steps))
        # a waypoint the spoon cannot reach (the tank stops it short of the floor, or a ball
        # is in the way) counts as reached once the spoon has stalled for a few steps
        stalled = vel.norm(dim=-1) < 0.05
        self.stall = torch.where(stalled, self.stall + 1, torch.zeros_like(self.stall))
        reached |= self.stall >= 6
        advance = ((self.phase == APPROACH) | (self.phase == DIP) | (self.phase == LIFT)) & reached
        advance |= slide_done
        self.anchor = torch.where((slide_done)[:, None], pos, self.anchor)
        self.phase = torch.where(advance, (self.phase + 1).clamp_max(HOLD), self.phase)
        self.stall = torch.where(advance, torch.zeros_like(self.stall), self.stall)
        self.phase_steps = torch.where(advance, torch.zeros_like(self.phase_steps), self.phase_steps + 1)
        # velocity-limited PD: slow near the ball so the spoon's wake does not push it away
        v_approach, v_dip, v_slide, v_lift = self.speeds
        vmax = torch.full((B,), v_approach)
        vmax = torch.where(self.phase == DIP, torch.full((B,), v_dip), vmax)
        vmax = torch.where(self.phase == SLIDE, torch.full((B,), v_slide), vmax)
        vmax = torch.where(self.phase == LIFT, torch.full((B,), v_lift), vmax)
        # through the surface (rim under the water until the base is out) the lift is slow
        crossing = (self.phase == LIFT) & (pos[:, 1] + h > self.water_level - 0.04) & (pos[:, 1] < self.water_level + 0.01)
        vmax = torch.where(crossing, torch.full((B,), self.surface_speed), vmax)
        v_des = self.position_gain * (goal - pos)
        v_des = v_des * (vmax / v_des.norm(dim=-1).clamp_min(1e-9)).clamp(max=1.0)[:, None]
        # while the bowl is under the ball(s) it also moves with them, so they do not drift off it
        under = ((self.phase == SLIDE) | (self.phase == LIFT)) & (pos[:, 1] < self.water_level + h)
        v_des = v_des + torch.stack([torch.where(under, ball_vx, torch.zeros_like(ball_vx)), torch.zeros_like(ball_vx)], -1)
        acc_xy = self.kd * (v_des - vel)
        acc_w = self.kp * (0.0 - spoon[:, 2]) - self.kd * spoon[:, 5]
        cmd = torch.cat([acc_xy, acc_w[:, None]], -1)
        return torch.maximum(torch.minimum(cmd, self.hi), self.lo)

    def from_state(self, state) -> torch.Tensor:
        """Command from a SimState2D."""
        return self(state.balls, state.ball_mask, state.ball_radius, state.spoon, state.spoon_shape)
