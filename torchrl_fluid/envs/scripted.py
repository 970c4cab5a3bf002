"""The paper's "manually designed" controller (Table 6) as a TorchRL policy module.

It wraps :class:`torchrl_fluid.sim.ScriptedScoop` (approach a ball, dip beside
it, slide under it, lift, hold) and reads only tensordict entries the env
writes, so it runs in a collector like any policy. It is privileged: it reads
the ball radii, spoon shape and pool geometry from ``"sim_params"``.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from ..sim import ScriptedScoop

#: The entry a learner writes the target choice to (see ScriptedScoopPolicy).
TARGET_CHOICE_KEY = "target_choice"
#: How a target choice in [-1, 1] is read (see ScriptedScoopPolicy).
CHOICE_MODES = ("rank", "position")

IN_KEYS = ["spoon", "balls", "ball_mask", "task", "step_count",
           ("sim_params", "ball_radius"), ("sim_params", "spoon_shape"), ("sim_params", "pool_box")]


class ScriptedScoopPolicy(TensorDictModuleBase):
    """Batched scripted scoop writing ``"action"`` in [-1, 1].

    Each scene's controller restarts when its ``step_count`` is 0 (a new
    episode). It aims only at good balls (``task`` > 0.5; any ball in the
    position mode below), floating ones first; a floating neighbour close
    enough to share the bowl is scooped with the target.

    An optional ``choice_key`` entry (B, 1) in [-1, 1], read at each episode's
    second step (``step_count`` 1, so it is the action taken on the first
    observation), switches the target to another ball
    (:meth:`~torchrl_fluid.sim.ScriptedScoop.choice_rank`); absent, or <= 0,
    the controller keeps its own choice. :class:`~torchrl_fluid.transforms.ResidualAction`
    with ``choice_key`` lets a learner write it.

    Two readings of the choice (``choice_mode``):

    * ``"rank"``: a rank among the *good* floating balls by distance from the
      spoon's start (:meth:`~torchrl_fluid.sim.ScriptedScoop.choice_rank`).
    * ``"position"``: a place, x = x0 + (choice + 1) / 2 (x1 - x0) across the
      pool; the scoop aims there (the floating ball nearest it, the bowl
      centred at the point, so an aim between two balls scoops both). In this
      mode the controller ignores ``task`` altogether (every present ball is
      a candidate), so its action depends only on the physical state and the
      choice. That is what makes trajectory HER exact on top of it: a
      trajectory relabelled with another task is one the env would have
      produced under that task from the same actions. With ``"rank"`` the
      scripted action, and which ball a recorded rank names, depend on the
      task.

    Args:
        batch_size: scenes of the env it drives.
        acceleration_bounds: ((lo_x, lo_y, lo_angle), (hi_x, hi_y, hi_angle)),
            the env's action scale (:attr:`FluidScoopEnv2D.pool.acceleration_bounds`).
        choice_key: the entry the choice is read from.
        choice_mode: ``"rank"`` (default) or ``"position"``, see above.
    """

    in_keys = IN_KEYS
    out_keys = ["action"]

    def __init__(self, batch_size: int, acceleration_bounds, choice_key: str = TARGET_CHOICE_KEY,
                 choice_mode: str = "rank"):
        super().__init__()
        if choice_mode not in CHOICE_MODES:
            raise ValueError(f"choice_mode must be one of {CHOICE_MODES}; got {choice_mode!r}")
        self.choice_key = choice_key
        self.choice_mode = choice_mode
        self.batch_size = int(batch_size)
        self.acceleration_bounds = acceleration_bounds
        self.lo = torch.tensor(acceleration_bounds[0], dtype=torch.float32)
        self.hi = torch.tensor(acceleration_bounds[1], dtype=torch.float32)
        self.controller: ScriptedScoop | None = None

    @classmethod
    def from_env(cls, env, choice_mode: str = "rank") -> "ScriptedScoopPolicy":
        return cls(env.batch_size[0], env.pool.acceleration_bounds, choice_mode=choice_mode)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        B = self.batch_size
        if tensordict.batch_size != torch.Size([B]):
            raise ValueError(f"ScriptedScoopPolicy was built for batch size {B}; got a tensordict of batch size "
                             f"{tuple(tensordict.batch_size)}")
        box = tensordict.get(("sim_params", "pool_box")).float()
        fresh = tensordict.get("step_count").reshape(B) == 0
        if self.controller is None:
            self.controller = ScriptedScoop(B, water_level=box[:, 3], floor=box[:, 2],
                                            accel_bounds=self.acceleration_bounds)
        if fresh.any():
            self.controller.reset(fresh)
            self.controller.water_level[fresh] = box[fresh, 3]
            self.controller.floor[fresh] = box[fresh, 2]
        position = self.choice_mode == "position"
        mask = tensordict.get("ball_mask")
        if not position:  # aim at good balls only; the position mode is blind to the task
            mask = mask & (tensordict.get("task") > 0.5)
        retarget = aim_x = aim_mask = None
        choice = tensordict.get(self.choice_key, None)
        if choice is not None:
            second = tensordict.get("step_count").reshape(B) == 1
            if position:
                c = choice.reshape(B).float().clamp(-1.0, 1.0)
                aim_x, aim_mask = box[:, 0] + 0.5 * (c + 1.0) * (box[:, 1] - box[:, 0]), second
            else:
                retarget = torch.where(second, self.controller.choice_rank(choice), torch.full((B,), -1))
        command = self.controller(
            tensordict.get("balls").float(), mask, tensordict.get(("sim_params", "ball_radius")).float(),
            tensordict.get("spoon").float(), tensordict.get(("sim_params", "spoon_shape")).float(),
            retarget=retarget, aim_x=aim_x, aim_mask=aim_mask,
        )
        action = 2.0 * (command - self.lo) / (self.hi - self.lo) - 1.0
        tensordict.set("action", action.clamp(-1.0, 1.0))
        return tensordict
