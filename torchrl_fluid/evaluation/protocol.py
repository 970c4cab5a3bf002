"""The paper's evaluation protocol (Tables 6 and 7).

Protocol: draw ``num_simulators`` unseen simulators from a distribution (a
seed different from training's), run ``trials`` episodes on each (new ball
layouts, new tasks, the same physical parameters), and report the
benchmark's metric at the end of each episode: its mean over everything, the
spread of the per-simulator means, and the per-simulator table
(:class:`~torchrl_fluid.evaluation.EvaluationResult`).

The env is any benchmark env of :mod:`torchrl_fluid.envs`, 2D or 3D (or one wrapped in
transforms): the protocol uses its ``distribution``, ``set_next_simulators``,
``set_seed``, ``max_steps``, ``episode_metric`` and ``metric_name``.
"""
from __future__ import annotations

import torch

from .statistics import EvaluationResult


def simulator_row(dist, params, variant: torch.Tensor, s: int, num_balls: int) -> dict:
    """The physical parameters of simulator ``s`` of a draw, as one row of the per-simulator table.

    2D distributions name (solver, resolution) variants; 3D ones name
    resolutions (solver "mpm3d") and draw a jet speed too.
    """
    v = dist.variants[int(variant[s])]
    solver, res = v if isinstance(v, tuple) else ("mpm3d", v)
    row = {"solver": solver, "resolution": res, "gravity": float(params.gravity[s]),
           "stiffness": float(params.stiffness[s])}
    if getattr(params, "jet_speed", None) is not None:
        row["jet_speed"] = float(params.jet_speed[s])
    row["density_ratio"] = [float(x) for x in params.density_ratio[s, :num_balls]]
    return row


def protocol_resets(env, num_simulators: int, trials: int, seed: int, simulators: list | None = None):
    """The protocol's episodes, B at a time: yields ``(jobs, reset tensordict)``.

    ``num_simulators`` parameter sets are drawn once from the env's
    distribution with ``seed``; each is reset ``trials`` times (a fresh layout
    and task each time, from ``seed + 1``). ``jobs`` lists the (simulator,
    trial) of each scene; a last, partial batch repeats its last simulator in
    the spare scenes. ``simulators``, when given, is filled with each
    simulator's parameters (the rows of :meth:`EvaluationResult.table`).
    """
    if not isinstance(num_simulators, int) or num_simulators < 1:
        raise ValueError(f"num_simulators must be an int >= 1; got {num_simulators!r}")
    if not isinstance(trials, int) or trials < 1:
        raise ValueError(f"trials must be an int >= 1; got {trials!r}")
    return _protocol_batches(env, num_simulators, trials, seed, simulators)


def _protocol_batches(env, num_simulators, trials, seed, simulators):
    B = env.batch_size[0]
    gen = torch.Generator().manual_seed(int(seed))
    dist = env.distribution
    params, variant = dist.sample(num_simulators, env.num_balls, env.num_balls, generator=gen)
    jobs = [(s, t) for s in range(num_simulators) for t in range(trials)]
    if simulators is not None:
        simulators.extend(simulator_row(dist, params, variant, s, env.num_balls) for s in range(num_simulators))
    env.set_seed(int(seed) + 1)
    for start in range(0, len(jobs), B):
        batch = jobs[start:start + B]
        rows = torch.tensor([s for s, _ in batch] + [batch[-1][0]] * (B - len(batch)))
        env.set_next_simulators(params.index(rows), variant[rows])
        yield batch, env.reset()


@torch.no_grad()
def evaluate(env, policy, num_simulators: int = 20, trials: int = 3, seed: int = 12345,
             label: str = "", progress: bool = False) -> EvaluationResult:
    """Run the protocol on ``env`` (any batch size) with ``policy`` (a TensorDict module).

    The env's own distribution supplies the simulators: ``num_simulators``
    parameter sets are drawn once with ``seed``; each is then run ``trials``
    times, every trial with a fresh layout (and task). The simulators are
    spread over the env's B scenes, B episodes at a time.

    A batch stops early once every scene is done or its score is final
    (``env.metric_settled``: e.g. Balance3D once a ball has left the region).

    Returns:
        An :class:`EvaluationResult` with the per-episode metric at each episode's last step.
    """
    simulators = []
    episodes = protocol_resets(env, num_simulators, trials, seed, simulators)
    values = torch.zeros(num_simulators, trials)
    done = 0
    for batch, td in episodes:
        settled = getattr(env, "metric_settled", None)
        for _ in range(env.max_steps):
            td = env.step(policy(td))
            over = td.get(("next", "done")).reshape(-1)
            if settled is not None:
                over = over | settled(td.get("next"))
            if bool(over.all()):  # every score is final: the rest of the episode cannot change it
                break
            td = td.get("next")
        metric = env.episode_metric(td.get("next"))
        for k, (s, t) in enumerate(batch):
            values[s, t] = metric[k]
        done += len(batch)
        if progress:
            print(f"[evaluate] {label or 'policy'}: {done}/{num_simulators * trials} episodes", flush=True)
    return EvaluationResult(env.metric_name, values, simulators, label=label)
