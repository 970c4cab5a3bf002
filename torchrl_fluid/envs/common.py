"""What every batched fluid env shares, whatever the simulator's dimension.

:class:`FluidEnvBase` is a TorchRL ``EnvBase`` over a *pool* of batched
simulators (:class:`~torchrl_fluid.sim.SimulatorPool2D` or
:class:`~torchrl_fluid.sim.SimulatorPool3D`): B scenes, each episode's
simulator drawn from a distribution with the env's own ``torch.Generator``.
It holds the dimension-free machinery, so the 2D scooping envs
(:mod:`.base`) and the 3D spout envs (:mod:`.base3d`) differ only in their
specs, their action scaling and their observation:

* partial reset over the ``"_reset"`` flags (only the flagged scenes are
  redrawn; the others keep their state and keep evolving untouched);
* the next simulators, either drawn or given with :meth:`set_next_simulators`
  (the evaluation protocol replays the same unseen simulators); with
  :meth:`use_simulator_set` they are drawn from a set drawn once (the paper
  trains on 20 simulators);
* seeding: one generator for parameters, layouts and tasks;
* the task: drawn per episode, fixed with :meth:`set_task`, or given in the
  reset tensordict under :attr:`task_key`; checked by :meth:`_check_task`;
* step counting, truncation after ``max_steps`` or a divergence, and a
  logged record of every divergence (:attr:`divergences`);
* rendering one scene, the episode-metric hook;
* closing: :meth:`close` (also run when the env is collected) hands the
  pool's compiled simulators to the next env of the same configuration in
  the process, so it starts without compiling.

A subclass builds ``self.pool`` and its specs, and provides
``_check_task``, ``_draw_task``, ``_store_reset``, ``_command``,
``_observation`` and ``reward_fn``.
"""
from __future__ import annotations

import logging
import sys
from typing import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite
from torchrl.envs import EnvBase

from ..sim import DIVERGENCE_REASONS

logger = logging.getLogger("torchrl_fluid.envs")


def check_batch_and_steps(batch_size, max_steps) -> None:
    """ValueError unless both are ints >= 1."""
    if not isinstance(batch_size, int) or isinstance(batch_size, bool) or batch_size < 1:
        raise ValueError(f"batch_size must be an int >= 1; got {batch_size!r}")
    if not isinstance(max_steps, int) or isinstance(max_steps, bool) or max_steps < 1:
        raise ValueError(f"max_steps must be an int >= 1; got {max_steps!r}")


class FluidEnvBase(EnvBase):
    """Batched fluid env over a simulator pool: resets, seeding, task, steps, divergences.

    Args:
        batch_size: scenes B.
        max_steps: control steps per episode.
        seed: seeds the env's generator (``None``: a random seed).
        device: where the tensordicts live.
    """

    #: The task's pure reward function ``reward_fn(next_td, task) -> (B, 1)``.
    reward_fn: Callable[[TensorDictBase, torch.Tensor | None], torch.Tensor]
    #: The tensordict entry that holds the task (read from a reset tensordict too).
    task_key: str = "task"

    def __init__(self, batch_size: int, *, max_steps: int, seed: int | None = None,
                 device: str | torch.device = "cpu"):
        check_batch_and_steps(batch_size, max_steps)
        super().__init__(device=device, batch_size=torch.Size([batch_size]))
        self.max_steps = max_steps
        self._generator = torch.Generator()
        self._generator.manual_seed(int(torch.empty((), dtype=torch.int64).random_().item()) if seed is None else int(seed))
        self._fixed_task: torch.Tensor | None = None
        self._next_simulators = None
        self._simulator_set = None  # (params, variant) of the set each episode draws from, or None
        self._step_count = torch.zeros(batch_size, 1, dtype=torch.int64)
        self.divergences: list[dict] = []

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Close the env and hand its compiled simulators to the next env built with the same configuration.

        A closed env whose pool was handed on refuses to step. The pool is not
        handed on while something else holds it (``env.pool`` kept in a
        variable, a policy built on it): it then goes with its last holder.
        """
        pool = self.__dict__.get("pool")
        # refs to the pool: the env's attribute, this local and getrefcount's argument
        if pool is not None and not pool.released and sys.getrefcount(pool) <= 3:
            pool.release()
        del pool
        super().close(raise_if_closed=raise_if_closed)

    # ------------------------------------------------------------------ specs
    def _done_spec(self) -> Composite:
        """done / terminated / truncated, (B, 1) bool each."""
        B = self.batch_size[0]
        return Composite(
            done=Categorical(2, (B, 1), dtype=torch.bool),
            terminated=Categorical(2, (B, 1), dtype=torch.bool),
            truncated=Categorical(2, (B, 1), dtype=torch.bool),
            shape=(B,),
        )

    # ------------------------------------------------------------- simulators
    def set_next_simulators(self, params, variant: torch.Tensor | None = None) -> None:
        """Use these scene parameters (one row per scene being reset) at the next reset instead of a draw.

        ``variant`` indexes :attr:`distribution.variants` (default: the first).
        The evaluation protocol uses it to replay the same unseen simulators.
        """
        variant = torch.zeros(params.n, dtype=torch.long) if variant is None else torch.as_tensor(variant).long().reshape(-1)
        if variant.numel() != params.n:
            raise ValueError(f"variant must have one entry per simulator ({params.n}); got {variant.numel()}")
        self._next_simulators = (params, variant)

    def _next_params(self, n: int):
        """The (params, variant) of the ``n`` scenes being reset: given, or drawn."""
        if self._next_simulators is not None:
            params, variant = self._next_simulators
            self._next_simulators = None
            if params.n != n:
                raise ValueError(f"set_next_simulators gave {params.n} simulators but {n} scenes are being reset")
            return params, variant
        return self._draw_params(n)

    def use_simulator_set(self, size: int | None, seed: int = 0) -> None:
        """Draw each new episode's simulator from ``size`` simulators drawn once with ``seed`` (None: no set).

        The paper trains on a fixed set ("we sample from 20 simulators", its
        appendix A); without a set every episode draws a fresh simulator from
        the distribution. The set holds physical parameters and the solver and
        resolution; layouts and tasks are still drawn per episode. Simulators
        given with :meth:`set_next_simulators` (the evaluation protocol's
        unseen ones) take precedence.
        """
        if size is None:
            self._simulator_set = None
            return
        if not isinstance(size, int) or isinstance(size, bool) or size < 1:
            raise ValueError(f"the simulator set's size must be an int >= 1 or None; got {size!r}")
        gen = torch.Generator().manual_seed(int(seed))
        self._simulator_set = self.distribution.sample(size, self.num_balls, self.num_balls, generator=gen)

    @property
    def simulator_set(self):
        """The (params, variant) of the set :meth:`use_simulator_set` drew, or None."""
        return self._simulator_set

    def _draw_params(self, n: int):
        """``n`` scenes' (params, variant): from the simulator set if there is one, else the distribution."""
        if self._simulator_set is not None:
            params, variant = self._simulator_set
            rows = torch.randint(params.n, (n,), generator=self._generator)
            return params.index(rows), variant[rows]
        return self.distribution.sample(n, self.num_balls, self.num_balls, generator=self._generator)

    # ------------------------------------------------------------------ tasks
    def set_task(self, task: torch.Tensor | None) -> None:
        """Fix the task of every future episode (one row, or one per scene); None draws again."""
        if task is None:
            self._fixed_task = None
            return
        self._fixed_task = self._check_task(torch.as_tensor(task, dtype=torch.float32), self.batch_size[0])

    def _chosen_task(self, ids: torch.Tensor, tensordict: TensorDictBase | None, draw: Callable[[], torch.Tensor]):
        """The task of the scenes ``ids``: the reset tensordict's, else the fixed one, else ``draw()``."""
        user = tensordict.get(self.task_key, None) if tensordict is not None else None
        if user is not None:
            B = self.batch_size[0]
            return self._check_task(torch.as_tensor(user).reshape(B, -1)[ids].float(), int(ids.numel()))
        if self._fixed_task is not None:
            return self._fixed_task[ids]
        return draw()

    def _check_task(self, task: torch.Tensor, n: int) -> torch.Tensor:
        """``task`` for ``n`` scenes in its checked form; ValueError saying what is valid."""
        raise NotImplementedError

    def validate_task(self, task: torch.Tensor) -> None:
        """Subclass hook: raise ValueError for tasks the benchmark does not allow."""

    # ------------------------------------------------------------------ reset
    def _reset_mask(self, tensordict: TensorDictBase | None) -> torch.Tensor:
        B = self.batch_size[0]
        if tensordict is not None and "_reset" in tensordict.keys():
            return tensordict.get("_reset").reshape(B).bool()
        return torch.ones(B, dtype=torch.bool)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        ids = torch.nonzero(self._reset_mask(tensordict)).flatten()
        if ids.numel():
            params, variant = self._next_params(int(ids.numel()))
            params = self._before_reset(ids, params, tensordict)
            self.pool.reset(params, variant, env_ids=ids, generator=self._generator)
            self._step_count[ids] = 0
            self._store_reset(ids, params, variant, tensordict)
        out = self._observation(self.pool.state(grid=True))
        out.update(self.full_done_spec.zero())
        return out

    def _before_reset(self, ids: torch.Tensor, params, tensordict: TensorDictBase | None):
        """Subclass hook: the parameters of the scenes ``ids`` as they go to the pool (unchanged by default)."""
        return params

    def _store_reset(self, ids: torch.Tensor, params, variant: torch.Tensor, tensordict: TensorDictBase | None) -> None:
        """Subclass hook: record the reset scenes' task and parameters (after the pool's reset)."""
        raise NotImplementedError

    # ------------------------------------------------------------------- step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        command = self._command(tensordict.get("action"))
        self.pool.step(command)
        state = self.pool.state(grid=True)
        self._step_count += 1
        self._after_step(state)
        out = self._observation(state)
        diverged = state.diverged.reshape(-1, 1)
        if diverged.any():
            self._log_divergence(torch.nonzero(diverged.flatten()).flatten().tolist())
        reward = self.reward_fn(out, None)
        truncated = (self._step_count >= self.max_steps) | diverged
        terminated = torch.zeros_like(truncated)
        out.set("reward", reward)
        out.set("terminated", terminated)
        out.set("truncated", truncated)
        out.set("done", terminated | truncated)
        return out

    def _command(self, action) -> torch.Tensor:
        """The checked action as the pool's command."""
        raise NotImplementedError

    def _after_step(self, state) -> None:
        """Subclass hook: update per-episode bookkeeping from the new state (nothing by default)."""

    def _observation(self, state) -> TensorDict:
        raise NotImplementedError

    def _log_divergence(self, scenes: list[int]) -> None:
        for b in scenes:
            sim = self.pool.simulator(b)
            code = int(sim.diverged.to_torch()[b])
            record = {"scene": b, "step": int(self._step_count[b]), "reason": DIVERGENCE_REASONS.get(code, "unknown"),
                      "parameters": self.pool.scene_parameters(b)}
            self.divergences.append(record)
            logger.warning("scene %d diverged at step %d (%s); its episode ends (truncated). Parameters: %s",
                           b, record["step"], record["reason"], record["parameters"])

    # ---------------------------------------------------------------- seeding
    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self._generator.manual_seed(int(seed))

    # -------------------------------------------------------------- rendering
    def render(self, scene: int = 0, size: int = 384, **kwargs):
        """An (H, W, 3) uint8 numpy frame of one scene."""
        B = self.batch_size[0]
        if not 0 <= int(scene) < B:
            raise ValueError(f"scene must lie in [0, {B - 1}]; got {scene}")
        frame = self.pool.render(int(scene), size=size, **kwargs)
        return frame.cpu().numpy() if isinstance(frame, torch.Tensor) else frame

    # ----------------------------------------------------------------- metric
    def episode_metric(self, td: TensorDictBase) -> torch.Tensor:
        """(B,) the benchmark's score of a final state (subclasses define it)."""
        raise NotImplementedError

    def metric_settled(self, td: TensorDictBase) -> torch.Tensor:
        """(B,) bool: scenes whose :meth:`episode_metric` can no longer change in this episode.

        The protocol stops an episode batch early once every scene is settled
        or done. Default: never settled (the metric is read at the episode's end).
        """
        return torch.zeros(self.batch_size[0], dtype=torch.bool)

    @property
    def metric_name(self) -> str:
        raise NotImplementedError
