"""A behaviour policy that fills the replay buffer with demonstrations before the learner acts.

Off-policy RL on a sparse reward (no ball in the spoon, no reward) spends
its first hours finding the reward at all. Seeding the buffer with episodes
of a scripted controller (plus Gaussian noise, so the critic sees actions
around the demonstrations) is the standard remedy (e.g. DDPG from
demonstrations, Vecerik et al. 2017); the learner then improves on what the
demonstrator does. The paper starts from uniform random actions instead;
``train.prefill.policy`` picks either.

:class:`PrefillPolicy` holds both policies and a switch. The switch is a
registered buffer, so a multi-process collector's ``update_policy_weights_()``
carries it to the workers with the weights. Every step it acts it writes
``"demonstration"`` (bool, one per scene): true for the demonstrator's steps,
so the loss can tell them apart (:class:`~torchrl_fluid.objectives.ContextSACLoss`'s
behaviour-cloning term).
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.modules import AdditiveGaussianModule


class ZeroAction(TensorDictModuleBase):
    """Writes a zero action of ``action_spec``'s shape.

    On a residual env (:class:`~torchrl_fluid.transforms.ResidualAction`) the
    zero action is the base controller itself, so this is that env's demonstrator.
    """

    out_keys = ["action"]

    def __init__(self, action_spec, in_key: str = "step_count"):
        super().__init__()
        self.in_keys = [in_key]  # any entry with the env's batch shape
        self.action_spec = action_spec

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        zero = self.action_spec.zero()
        shape = (*tensordict.batch_size, *zero.shape[len(tensordict.batch_size):])
        tensordict.set("action", zero.expand(shape).clone().to(tensordict.device or zero.device))
        return tensordict


def noisy_policy(policy: TensorDictModuleBase, action_spec, sigma: float) -> TensorDictModuleBase:
    """``policy`` followed by constant Gaussian action noise of std ``sigma``, kept inside ``action_spec``.

    The noise is TorchRL's :class:`~torchrl.modules.AdditiveGaussianModule`
    (not annealed): it applies under the collector's default (random)
    exploration and is off under deterministic exploration.
    """
    sigma = float(sigma)
    if not sigma >= 0.0:
        raise ValueError(f"the prefill noise must be a std >= 0; got {sigma!r}")
    if sigma == 0.0:
        return policy
    noise = AdditiveGaussianModule(spec=action_spec, sigma_init=sigma, sigma_end=sigma, annealing_num_steps=1,
                                   safe=True)
    return TensorDictSequential(policy, noise)


class PrefillPolicy(TensorDictModuleBase):
    """Acts with ``prefill`` while :attr:`active`, then with ``policy`` (in all but ``demo_rows`` scenes).

    Args:
        policy: the learner's acting policy.
        prefill: the demonstrator (e.g. :func:`noisy_policy` over the scripted controller).
        demo_key: the entry marking the demonstrator's steps.
        demo_rows: after :meth:`finish`, the demonstrator keeps acting in the
            first ``demo_rows`` scenes of every batch (0: the learner acts in
            all), so demonstrations keep coming in beside the learner's episodes.
        active: whether to start with the demonstrator. Switch at an episode
            boundary with :meth:`finish`; the acting policies keep per-episode
            state (the online context of z), so a mid-episode switch would hand
            the learner an episode it did not start.
    """

    def __init__(self, policy: TensorDictModuleBase, prefill: TensorDictModuleBase, active: bool = True,
                 demo_key: str = "demonstration", demo_rows: int = 0):
        super().__init__()
        if int(demo_rows) < 0:
            raise ValueError(f"demo_rows must be >= 0; got {demo_rows}")
        self.demo_rows = int(demo_rows)
        self.policy = policy
        self.prefill = prefill
        self.demo_key = demo_key
        self.in_keys = list(dict.fromkeys([*policy.in_keys, *prefill.in_keys]))
        self.out_keys = list(dict.fromkeys([*policy.out_keys, *prefill.out_keys, demo_key]))
        self.register_buffer("_active", torch.tensor(bool(active)))

    @property
    def active(self) -> bool:
        """Whether the demonstrator acts."""
        return bool(self._active)

    def finish(self) -> None:
        """Hand over to the learner (for the next episode on)."""
        self._active.fill_(False)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        active = self.active
        if active:
            out = self.prefill(tensordict)
            shown = torch.ones((*out.batch_size, 1), dtype=torch.bool, device=out.device)
        else:
            rows = min(self.demo_rows, tensordict.batch_size[0] if tensordict.batch_dims else 0)
            shown_action = self.prefill(tensordict.clone(False)).get("action") if rows else None
            out = self.policy(tensordict)
            shown = torch.zeros((*out.batch_size, 1), dtype=torch.bool, device=out.device)
            if rows:
                shown[:rows] = True
                action = out.get("action").clone()
                action[:rows] = shown_action[:rows]
                out.set("action", action)
        out.set(self.demo_key, shown)
        return out
