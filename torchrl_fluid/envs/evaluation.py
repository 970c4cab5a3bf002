"""The paper's evaluation protocol (Tables 6 and 7) and one-call episode recording.

Protocol: draw ``num_simulators`` unseen simulators from a distribution (a
seed different from training's), run ``trials`` episodes on each (new ball
layouts, new tasks, the same physical parameters), and report the
benchmark's metric at the end of each episode: its mean over everything, the
spread of the per-simulator means, and the per-simulator table.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import torch
from tensordict import TensorDict

from ..sim.scene2d.params import SceneParams2D
from ..utils.video import save_video


@dataclass
class EvaluationResult:
    """Per-episode metrics of an evaluation (rows: simulators, columns: trials)."""

    metric_name: str
    values: torch.Tensor  # (num_simulators, trials)
    simulators: list[dict] = field(default_factory=list)
    label: str = ""

    @property
    def mean(self) -> float:
        return float(self.values.mean())

    @property
    def std_over_simulators(self) -> float:
        per_sim = self.values.mean(1)
        return float(per_sim.std(unbiased=True)) if per_sim.numel() > 1 else 0.0

    @property
    def stderr(self) -> float:
        n = self.values.shape[0]
        return self.std_over_simulators / math.sqrt(n) if n > 1 else 0.0

    def summary(self) -> dict:
        """The JSON form: the statistics, and the per-episode values and simulators they came from
        (so a later comparison can pair two methods' scores simulator by simulator)."""
        return {"label": self.label, "metric": self.metric_name, "mean": round(self.mean, 4),
                "std_over_simulators": round(self.std_over_simulators, 4), "stderr": round(self.stderr, 4),
                "num_simulators": int(self.values.shape[0]), "trials": int(self.values.shape[1]),
                "values": [[round(float(v), 4) for v in row] for row in self.values.tolist()],
                "simulators": self.simulators}

    @classmethod
    def from_summary(cls, summary: dict) -> "EvaluationResult":
        """Back from :meth:`summary` (a ``results.json`` entry); it must hold the per-episode ``values``."""
        if "values" not in summary:
            raise ValueError(f"the result {summary.get('label', '?')!r} has no per-episode 'values' (written "
                             "before they were kept); rerun its evaluation to pair it with another")
        return cls(summary["metric"], torch.tensor(summary["values"], dtype=torch.float32),
                   list(summary.get("simulators", [])), label=summary.get("label", ""))

    def table(self) -> str:
        """A Markdown table: one row per simulator, then the mean +- spread."""
        keys = [k for k in ("solver", "resolution", "gravity", "stiffness", "density_ratio") if self.simulators and k in self.simulators[0]]
        head = "| sim | " + " | ".join(keys) + " | " + " | ".join(f"trial {t + 1}" for t in range(self.values.shape[1])) + " | mean |"
        lines = [head, "|" + "---|" * (len(keys) + self.values.shape[1] + 2)]
        for i, row in enumerate(self.values):
            info = self.simulators[i] if i < len(self.simulators) else {}
            cells = [_fmt(info.get(k)) for k in keys]
            lines.append(f"| {i} | " + " | ".join(cells) + " | " + " | ".join(f"{v:.2f}" for v in row.tolist()) + f" | {row.mean():.2f} |")
        lines.append(f"\n**{self.label or 'policy'}: {self.metric_name} = {self.mean:.3f} +- {self.std_over_simulators:.3f}** "
                     f"(mean over {self.values.shape[0]} simulators x {self.values.shape[1]} trials; +- is the std of the per-simulator means)")
        return "\n".join(lines)


def without_episodes(summary: dict) -> dict:
    """A :meth:`EvaluationResult.summary` without its per-episode values and simulators (for printing)."""
    return {k: v for k, v in summary.items() if k not in ("values", "simulators")}


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.3g}"
    if isinstance(v, list):
        return "[" + ", ".join(f"{x:.2f}" for x in v) + "]"
    return str(v)


def comparison_table(results: list[EvaluationResult]) -> str:
    """Table 6/7 form: one row per method with mean and spread."""
    lines = ["| method | metric | mean | std over simulators | simulators x trials |", "|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r.label} | {r.metric_name} | {r.mean:.3f} | {r.std_over_simulators:.3f} | "
                     f"{r.values.shape[0]} x {r.values.shape[1]} |")
    return "\n".join(lines)


def _unpairable(a: EvaluationResult, b: EvaluationResult) -> str:
    """Why ``a`` and ``b`` cannot be paired simulator by simulator ('' when they can)."""
    if a.metric_name != b.metric_name:
        return f"different metrics ({a.metric_name!r}, {b.metric_name!r})"
    if a.values.shape != b.values.shape:
        return (f"{tuple(a.values.shape)} against {tuple(b.values.shape)} simulators x trials; "
                "run both with the same protocol")
    if a.simulators != b.simulators:
        return "they were evaluated on different simulators (another protocol seed, distribution or setting)"
    return ""


def can_pair(a: EvaluationResult, b: EvaluationResult) -> bool:
    """Whether :func:`paired_difference` applies: same metric, simulators and trials."""
    return not _unpairable(a, b)


def paired_difference(a: EvaluationResult, b: EvaluationResult) -> dict:
    """``a`` minus ``b`` on the same simulators, paired simulator by simulator.

    Two methods evaluated with the same protocol seed face the same unseen
    simulators, so the per-simulator difference removes the simulators' own
    spread (an easy simulator is easy for both). Returns the mean difference,
    its standard error over simulators, and on how many simulators ``a``
    scored above, below and level with ``b``.

    Raises:
        ValueError: when the two were not run on the same simulators and trials.
    """
    why = _unpairable(a, b)
    if why:
        raise ValueError(f"cannot pair {a.label!r} with {b.label!r}: {why}")
    diff = a.values.mean(1) - b.values.mean(1)
    n = diff.numel()
    stderr = float(diff.std(unbiased=True)) / math.sqrt(n) if n > 1 else 0.0
    return {"a": a.label, "b": b.label, "metric": a.metric_name, "mean_difference": round(float(diff.mean()), 4),
            "stderr": round(stderr, 4), "simulators_above": int((diff > 1e-9).sum()),
            "simulators_below": int((diff < -1e-9).sum()), "simulators_level": int((diff.abs() <= 1e-9).sum()),
            "episodes_a": round(float(a.values.sum()), 4), "episodes_b": round(float(b.values.sum()), 4)}


def paired_table(pairs: list[dict]) -> str:
    """Rows of :func:`paired_difference` as a Markdown table."""
    lines = ["| method | against | metric | mean difference | stderr (paired) | simulators above / below / level | total |",
             "|---|---|---|---|---|---|---|"]
    for p in pairs:
        lines.append(f"| {p['a']} | {p['b']} | {p['metric']} | {p['mean_difference']:+.3f} | {p['stderr']:.3f} | "
                     f"{p['simulators_above']} / {p['simulators_below']} / {p['simulators_level']} | "
                     f"{p['episodes_a']:g} vs {p['episodes_b']:g} |")
    return "\n".join(lines)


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
        for s in range(num_simulators):
            solver, res = dist.variants[int(variant[s])]
            simulators.append({"solver": solver, "resolution": res, "gravity": float(params.gravity[s]),
                               "stiffness": float(params.stiffness[s]),
                               "density_ratio": [float(x) for x in params.density_ratio[s, : env.num_balls]]})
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

    Returns:
        An :class:`EvaluationResult` with the per-episode metric at each episode's last step.
    """
    simulators = []
    episodes = protocol_resets(env, num_simulators, trials, seed, simulators)
    values = torch.zeros(num_simulators, trials)
    done = 0
    for batch, td in episodes:
        for _ in range(env.max_steps):
            td = env.step(policy(td))
            if bool(td.get(("next", "done")).all()):
                break
            td = td.get("next")
        metric = env.episode_metric(td.get("next"))
        for k, (s, t) in enumerate(batch):
            values[s, t] = metric[k]
        done += len(batch)
        if progress:
            print(f"[evaluate] {label or 'policy'}: {done}/{num_simulators * trials} episodes", flush=True)
    return EvaluationResult(env.metric_name, values, simulators, label=label)


@torch.no_grad()
def record_episode(env, policy, path: str | Path, scene: int = 0, max_steps: int | None = None,
                   frame_every: int = 1, size: int = 320, fps: int = 30) -> tuple[Path, TensorDict]:
    """Run one episode from a reset and write scene ``scene``'s frames to ``path`` (.mp4 or .gif).

    Returns the written path and the stacked rollout tensordict.
    """
    steps = env.max_steps if max_steps is None else int(max_steps)
    td = env.reset()
    frames = [env.render(scene, size=size)]
    tds = []
    for t in range(steps):
        td = policy(td)
        td = env.step(td)
        tds.append(td.clone())
        if (t + 1) % frame_every == 0:
            frames.append(env.render(scene, size=size))
        nxt = td.get("next")
        if bool(nxt.get("done")[scene].all()):
            break
        td = nxt.exclude("reward")  # the next step's input: observations and done flags
    written = save_video(frames, Path(path), fps=fps)
    return written, torch.stack(tds, 0)
