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

from ..sim.scripted import ScriptedScoop

#: The entry a learner writes the target choice to (see ScriptedScoopPolicy).
TARGET_CHOICE_KEY = "target_choice"

IN_KEYS = ["spoon", "balls", "ball_mask", "task", "step_count",
           ("sim_params", "ball_radius"), ("sim_params", "spoon_shape"), ("sim_params", "pool_box")]


class ScriptedScoopPolicy(TensorDictModuleBase):
    """Batched scripted scoop writing ``"action"`` in [-1, 1].

    Each scene's controller restarts when its ``step_count`` is 0 (a new
    episode). It aims only at good balls (``task`` > 0.5), floating ones first; a
    floating neighbour close enough to share the bowl is scooped with the target.

    An optional ``choice_key`` entry (B, 1) in [-1, 1], read at each episode's
    second step (``step_count`` 1, so it is the action taken on the first
    observation), switches the target to another ball
    (:meth:`~torchrl_fluid.sim.ScriptedScoop.choice_rank`); absent, or <= 0,
    the controller keeps its own choice. :class:`~torchrl_fluid.transforms.ResidualAction`
    with ``choice_key`` lets a learner write it.

    Args:
        batch_size: scenes of the env it drives.
        acceleration_bounds: ((lo_x, lo_y, lo_angle), (hi_x, hi_y, hi_angle)),
            the env's action scale (:attr:`FluidScoopEnv2D.pool.acceleration_bounds`).
    """

    in_keys = IN_KEYS
    out_keys = ["action"]

    def __init__(self, batch_size: int, acceleration_bounds, choice_key: str = TARGET_CHOICE_KEY):
        super().__init__()
        self.choice_key = choice_key
        self.batch_size = int(batch_size)
        self.acceleration_bounds = acceleration_bounds
        self.lo = torch.tensor(acceleration_bounds[0], dtype=torch.float32)
        self.hi = torch.tensor(acceleration_bounds[1], dtype=torch.float32)
        self.controller: ScriptedScoop | None = None

    @classmethod
    def from_env(cls, env) -> "ScriptedScoopPolicy":
        return cls(env.batch_size[0], env.pool.acceleration_bounds)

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
        mask = tensordict.get("ball_mask") & (tensordict.get("task") > 0.5)
        retarget = None
        choice = tensordict.get(self.choice_key, None)
        if choice is not None:
            second = tensordict.get("step_count").reshape(B) == 1
            retarget = torch.where(second, self.controller.choice_rank(choice), torch.full((B,), -1))
        command = self.controller(
            tensordict.get("balls").float(), mask, tensordict.get(("sim_params", "ball_radius")).float(),
            tensordict.get("spoon").float(), tensordict.get(("sim_params", "spoon_shape")).float(),
            retarget=retarget,
        )
        action = 2.0 * (command - self.lo) / (self.hi - self.lo) - 1.0
        tensordict.set("action", action.clamp(-1.0, 1.0))
        return tensordict
