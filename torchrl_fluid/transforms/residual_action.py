"""Residual control: the agent's action corrects a base controller's action instead of replacing it.

Residual policy learning (Silver et al. 2018, "Residual Policy Learning";
Johannink et al. 2019, "Residual Reinforcement Learning for Robot Control")
treats a hand-designed controller as part of the environment: the env applies

    applied = clip(base(s) + scale * a, -1, 1)

where ``a`` in [-1, 1] is what the agent outputs. A zero residual is the base
controller, so learning starts from its performance (here the scripted
scoop, which lifts about one ball per episode) rather than from random
flailing, and the learner only has to find what to change. The replay buffer
stores ``a`` (the agent's action), so SAC, the context encoder and HER work
unchanged: the residual MDP is just another MDP.

:class:`ResidualAction` is this as a TorchRL transform. Its inverse (run by
:class:`~torchrl.envs.TransformedEnv` before each base-env step) calls the
base controller on the step's input tensordict and adds the scaled action.
The input is cloned first (:meth:`Transform.inv`), so the collected data keeps
the agent's ``a``; the applied action is written to ``applied_key`` in the
``"next"`` entry, so a rollout records what the spoon was told.

The base controller's action for each state is also an observation
(``base_key``, on by default). The scripted controller is a state machine
(approach, dip, slide, lift, hold) whose phase is not in the env's
observations, so without it the residual MDP is partially observed: the same
spoon and balls call for different corrections in different phases, and the
critic cannot tell them apart. With it the policy and the critic see what the
base is about to do, as in Silver et al.'s f(s, pi_0(s)). The base is called
once per state, when the state is observed (reset and step), and the inverse
reuses that action, so a stateful base steps exactly as it would alone.

A residual cannot change *what* the base does, only how: a PD-tracking base
pulls the spoon back to its own waypoints, so a correction cannot make it go
for another ball. With ``choice_key`` the agent's action gets one more
component, in [-1, 1], which the transform hands to the base as
``choice_key`` instead of adding it (:class:`~torchrl_fluid.envs.ScriptedScoopPolicy`
reads it on an episode's first action and goes for another ball when it is
> 0). The agent so learns the base's one discrete decision, which ball to
scoop, beside the corrections: on the evaluation protocol the scripted scoop
lifts 1.08 balls going for the nearest floating ball and 1.17 to 1.33 going for
another (docs/results.md), and no one choice is best everywhere.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Bounded
from torchrl.envs.transforms import Transform


class ResidualAction(Transform):
    """Adds ``scale`` times the agent's action to a base controller's action before the env steps.

    Args:
        base: a policy module writing ``action_key`` in [-1, 1] from the env's
            observations (e.g. :class:`~torchrl_fluid.envs.ScriptedScoopPolicy`);
            it may keep per-episode state (the scripted controller restarts
            where ``step_count`` is 0).
        scale: the residual's size in units of the action range's half-width,
            > 0. 0.3 lets the agent move the base action by up to 30% of the
            range each way.
        action_key: the action entry (the env's action key).
        applied_key: where the applied (clipped) action is recorded in
            ``"next"``; None records nothing.
        base_key: the observation entry holding the base controller's action
            for the current state; None computes it in the inverse pass only
            (the agent then does not see it).
        choice_key: None (default), or the entry the agent's extra, last
            action component is handed to the base as (the action spec gains
            that component, bounded in [-1, 1]); it is not scaled or added.

    A partial reset (``"_reset"`` with some scenes false) keeps the stored
    base action of the scenes that go on, but the base is called on the whole
    batch, so a stateful base sees those scenes' state one extra time.
    """

    def __init__(self, base: TensorDictModuleBase, scale: float, action_key: str = "action",
                 applied_key: str | None = "applied_action", base_key: str | None = "base_action",
                 choice_key: str | None = None):
        super().__init__(in_keys_inv=[action_key], out_keys_inv=[action_key])
        scale = float(scale)
        if not scale > 0.0:
            raise ValueError(f"the residual scale must be > 0 (a fraction of the action range's half-width); "
                             f"got {scale!r}")
        self.base = base
        self.scale = scale
        self.action_key = action_key
        self.applied_key = applied_key
        self.base_key = base_key
        self.choice_key = choice_key

    def _base_action(self, observation: TensorDictBase, choice: torch.Tensor | None = None):
        observation = observation.clone(False)
        if choice is not None:
            observation.set(self.choice_key, choice)
        return self.base(observation).get(self.action_key)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        residual = tensordict.get(self.action_key, None)
        if residual is None:
            raise KeyError(f"ResidualAction needs the agent's {self.action_key!r} in the step input; "
                           f"it holds {list(tensordict.keys(True, True))}")
        choice = residual[..., -1:] if self.choice_key is not None else None
        base_action = tensordict.get(self.base_key, None) if self.base_key is not None else None
        if base_action is None:  # a step input the env did not produce (e.g. a hand-built tensordict)
            base_action = self._base_action(tensordict, choice)
        expected = base_action.shape[-1] + (choice is not None)
        if residual.shape[-1] != expected:
            extra = f" ({expected - 1} corrections, then the {self.choice_key!r} component)" if choice is not None else ""
            raise ValueError(f"ResidualAction expects the agent's {self.action_key!r} to have {expected} components"
                             f"{extra}; got shape {tuple(residual.shape)}")
        if choice is not None:  # the last component is the base's choice, not a correction
            tensordict.set(self.choice_key, choice)
            residual = residual[..., :-1]
        tensordict.set(self.action_key, (base_action.to(residual) + self.scale * residual).clamp(-1.0, 1.0))
        return tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        # ``tensordict`` is the step input after the inverse pass: its action is the applied one
        if self.applied_key is not None:
            next_tensordict.set(self.applied_key, tensordict.get(self.action_key))
        if self.base_key is not None:
            next_tensordict.set(self.base_key, self._base_action(next_tensordict, self._choice(tensordict)))
        return next_tensordict

    def _choice(self, tensordict: TensorDictBase) -> torch.Tensor | None:
        return tensordict.get(self.choice_key, None) if self.choice_key is not None else None

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if self.applied_key is not None:  # nothing applied yet: zeros, so every step carries the entry
            spec = self.parent.full_action_spec[self.action_key]
            tensordict_reset.set(self.applied_key, spec.zero())
        if self.base_key is not None:
            base_action = self._base_action(tensordict_reset)
            reset = tensordict.get("_reset", None) if tensordict is not None else None
            previous = tensordict.get(self.base_key, None) if tensordict is not None else None
            if reset is not None and previous is not None:  # scenes that go on keep their stored action
                keep = ~reset.reshape(base_action.shape[:-1] + (1,)).bool()
                base_action = torch.where(keep, previous.to(base_action), base_action)
            tensordict_reset.set(self.base_key, base_action)
        return tensordict_reset

    def transform_action_spec(self, action_spec):
        if self.choice_key is None:
            return action_spec
        leaf = action_spec[self.action_key]
        shape = leaf.shape[:-1] + (leaf.shape[-1] + 1,)
        action_spec[self.action_key] = Bounded(-1.0, 1.0, shape=shape, dtype=leaf.dtype, device=leaf.device)
        return action_spec

    def transform_observation_spec(self, observation_spec):
        for key in (self.applied_key, self.base_key):
            if key is not None:
                observation_spec[key] = self.parent.full_action_spec[self.action_key].clone()
        return observation_spec

    def __repr__(self) -> str:
        choice = f", choice_key={self.choice_key!r}" if self.choice_key is not None else ""
        return f"{type(self).__name__}(base={type(self.base).__name__}, scale={self.scale}{choice})"
