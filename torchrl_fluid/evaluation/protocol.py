"""The paper's evaluation protocol (Tables 6 and 7).

Protocol: draw ``num_simulators`` unseen simulators from a distribution (a
seed different from training's), run ``trials`` episodes on each (new ball
layouts, new tasks, the same physical parameters), and report the
benchmark's metric at the end of each episode: its mean over everything, the
spread of the per-simulator means, and the per-simulator table
(:class:`~torchrl_fluid.evaluation.EvaluationResult`).

Two orders of the episodes (:data:`PROTOCOLS`):

* ``"continual"`` (the default; the paper: z is "continually updated" on an
  unseen simulator): each scene holds one simulator for all its trials, run
  one after another; a policy with a context (an
  :class:`~torchrl_fluid.modules.AdaptivePolicy`) keeps it from trial to
  trial, adding the first T tuples of each new trajectory (equation 6), so a
  simulator's later trials use what its earlier ones saw; the context is
  cleared when the scene takes its next simulator.
* ``"episode"``: the trials are spread over the scenes as they come (a
  simulator's trials may run side by side), and every episode starts from a
  fresh context.

The two draw the same simulators but reset the scenes in another order, so
the layouts of the trials differ; compare methods under the same protocol
(results of different protocols are not paired).

The env is any benchmark env of :mod:`torchrl_fluid.envs`, 2D or 3D (or one wrapped in
transforms): the protocol uses its ``distribution``, ``set_next_simulators``,
``set_seed``, ``max_steps``, ``episode_metric`` and ``metric_name``.
"""
from __future__ import annotations

import time

import torch

from .statistics import EvaluationResult

#: The protocol's two episode orders (see the module docstring); the first is the default.
PROTOCOLS = ("continual", "episode")


def check_protocol(protocol: str) -> str:
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol must be one of {PROTOCOLS}; got {protocol!r}")
    return protocol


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


def protocol_resets(env, num_simulators: int, trials: int, seed: int, simulators: list | None = None,
                    protocol: str = "continual"):
    """The protocol's episodes, B at a time: yields ``(jobs, reset tensordict)``.

    ``num_simulators`` parameter sets are drawn once from the env's
    distribution with ``seed``; each is reset ``trials`` times (a fresh layout
    and task each time, from ``seed + 1``). ``jobs`` lists the (simulator,
    trial) of each scene: under ``"continual"`` B simulators at a time, all at
    the same trial, trial after trial; under ``"episode"`` the (simulator,
    trial) pairs in order. A last, partial batch repeats its last simulator in
    the spare scenes. ``simulators``, when given, is filled with each
    simulator's parameters (the rows of :meth:`EvaluationResult.table`).
    """
    if not isinstance(num_simulators, int) or num_simulators < 1:
        raise ValueError(f"num_simulators must be an int >= 1; got {num_simulators!r}")
    if not isinstance(trials, int) or trials < 1:
        raise ValueError(f"trials must be an int >= 1; got {trials!r}")
    return _protocol_batches(env, num_simulators, trials, seed, simulators, check_protocol(protocol))


def protocol_batches(num_simulators: int, trials: int, batch_size: int, protocol: str = "continual") -> list[list]:
    """The (simulator, trial) jobs of each batch of B scenes, in the order the protocol runs them."""
    B = int(batch_size)
    if check_protocol(protocol) == "continual":
        groups = [range(g, min(g + B, num_simulators)) for g in range(0, num_simulators, B)]
        return [[(s, t) for s in group] for group in groups for t in range(trials)]
    jobs = [(s, t) for s in range(num_simulators) for t in range(trials)]
    return [jobs[start:start + B] for start in range(0, len(jobs), B)]


def _protocol_batches(env, num_simulators, trials, seed, simulators, protocol):
    B = env.batch_size[0]
    gen = torch.Generator().manual_seed(int(seed))
    dist = env.distribution
    params, variant = dist.sample(num_simulators, env.num_balls, env.num_balls, generator=gen)
    if simulators is not None:
        simulators.extend(simulator_row(dist, params, variant, s, env.num_balls) for s in range(num_simulators))
    env.set_seed(int(seed) + 1)
    for batch in protocol_batches(num_simulators, trials, B, protocol):
        rows = torch.tensor([s for s, _ in batch] + [batch[-1][0]] * (B - len(batch)))
        env.set_next_simulators(params.index(rows), variant[rows])
        yield batch, env.reset()


def context_holders(policy) -> list:
    """The parts of ``policy`` that carry a context over steps (``reset_context``, ``start_trajectory``,
    ``reset_on_init``: an :class:`~torchrl_fluid.modules.AdaptivePolicy`, alone or inside a module)."""
    parts = policy.modules() if isinstance(policy, torch.nn.Module) else [policy]
    return [m for m in parts if all(hasattr(m, a) for a in ("reset_context", "start_trajectory", "reset_on_init"))]


@torch.no_grad()
def time_estimate(env, policy, num_simulators: int, trials: int, probe_steps: int = 2) -> dict:
    """How long :func:`evaluate` will take here, from the measured time of a few control steps.

    Resets the env and takes one step (its compile, which the estimate leaves
    out) and then ``probe_steps`` timed steps of all B scenes with ``policy``.
    The estimate is an upper bound: episodes that settle early stop early.
    (The protocol then reseeds the env and clears the policy's context, so the
    probe changes nothing it measures.)
    """
    probe_steps = max(1, min(int(probe_steps), env.max_steps - 1))
    td = env.reset()
    td = env.step(policy(td)).get("next")  # compiles the step and the policy (or loads them)
    start = time.perf_counter()
    for _ in range(probe_steps):
        td = env.step(policy(td)).get("next")
    per_step = (time.perf_counter() - start) / probe_steps
    batches = len(protocol_batches(num_simulators, trials, env.batch_size[0]))
    return {"seconds_per_step": per_step, "batches": batches, "steps": batches * env.max_steps,
            "seconds": per_step * batches * env.max_steps}


def estimate_line(label: str, estimate: dict, num_simulators: int, trials: int, batch_size: int) -> str:
    """The line a recipe prints before a protocol starts: its size and how long it will take here."""
    seconds = estimate["seconds"]
    if seconds < 120:
        took = f"{seconds:.0f} s"
    else:
        took = f"{seconds / 60:.1f} min" if seconds < 7200 else f"{seconds / 3600:.1f} h"
    return (f"[evaluate] {label or 'policy'}: {num_simulators} simulators x {trials} trials in {estimate['batches']} "
            f"batches of {batch_size} scenes x {estimate['steps'] // max(estimate['batches'], 1)} steps; "
            f"{estimate['seconds_per_step']:.3f} s per step here: at most {took}")


@torch.no_grad()
def evaluate(env, policy, num_simulators: int = 20, trials: int = 3, seed: int = 12345,
             label: str = "", progress: bool = False, protocol: str = "continual") -> EvaluationResult:
    """Run the protocol on ``env`` (any batch size) with ``policy`` (a TensorDict module).

    The env's own distribution supplies the simulators: ``num_simulators``
    parameter sets are drawn once with ``seed``; each is then run ``trials``
    times, every trial with a fresh layout (and task). The simulators are
    spread over the env's B scenes, B episodes at a time, in the order of
    ``protocol`` (:data:`PROTOCOLS`): ``"continual"`` runs a simulator's
    trials one after another on one scene and lets a policy's context carry
    over them (cleared when the scene takes a new simulator); ``"episode"``
    starts every episode from a fresh context. With ``progress`` it prints,
    before it starts, how long it will take here (:func:`time_estimate`), then
    a line after each batch.

    A batch stops early once every scene is done or its score is final
    (``env.metric_settled``: e.g. Balance3D once a ball has left the region).

    Returns:
        An :class:`EvaluationResult` with the per-episode metric at each episode's last step.
    """
    if progress:  # how long it will take, before it starts
        estimate = time_estimate(env, policy, num_simulators, trials)
        print(estimate_line(label, estimate, num_simulators, trials, env.batch_size[0]), flush=True)
    simulators = []
    episodes = protocol_resets(env, num_simulators, trials, seed, simulators, protocol)
    contexts = context_holders(policy)
    kept = [c.reset_on_init for c in contexts]
    try:
        for c in contexts:  # under "continual" an episode's start keeps the simulator's context
            c.reset_on_init = protocol == "episode"
        values = _run(env, policy, episodes, contexts, protocol, num_simulators, trials, label, progress)
    finally:
        for c, flag in zip(contexts, kept):
            c.reset_on_init = flag
    return EvaluationResult(env.metric_name, values, simulators, label=label, protocol=protocol)


def _run(env, policy, episodes, contexts, protocol, num_simulators, trials, label, progress) -> torch.Tensor:
    values = torch.zeros(num_simulators, trials)
    done = 0
    for batch, td in episodes:
        for c in contexts:
            if protocol == "episode" or batch[0][1] == 0:
                c.reset_context()  # a new simulator on every scene (or, per episode, a fresh context)
            else:
                c.start_trajectory()  # the next trial of the same simulators: the context carries over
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
    return values
