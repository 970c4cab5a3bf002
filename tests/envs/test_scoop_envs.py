"""Scoop2D / TargetedScoop2D: TorchRL compliance, determinism, partial reset, rewards, bad input."""
import logging

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

import torchrl_fluid
from torchrl_fluid.envs import ScriptedScoopPolicy, make_env
from torchrl_fluid.evaluation import (EvaluationResult, protocol_start_layouts, start_layouts, successes_by_layout,
                                      targeted_layout_statistics)
from torchrl_fluid.sim import MPMSimulator2D

SMALL = dict(distribution={"resolutions": (64,)}, obs_grid=(16, 16))


_CACHE = {}


@pytest.fixture(scope="module", autouse=True)
def _drop_cached_envs():
    """At the module's end the cached envs go, handing their simulators to later envs of the same configuration."""
    yield
    _CACHE.clear()


def small_env(name="Scoop2D", batch_size=4, seed=0, **kw):
    """A shared env per configuration: each new field layout costs a Taichi compile."""
    key = (name, batch_size, repr(sorted(kw.items())))
    if key not in _CACHE:
        _CACHE[key] = make_env(name, batch_size=batch_size, seed=seed, **{**SMALL, **kw})
    env = _CACHE[key]
    env.set_seed(seed)
    env.set_task(None)
    return env


def stack(tds):
    # the first step's input (a reset) has no root "reward"
    return torch.stack([t.exclude("reward") for t in tds], 0)


@pytest.mark.parametrize("name", ["Scoop2D", "TargetedScoop2D"])
@pytest.mark.parametrize("batch_size", [1, 4])
def test_check_env_specs(name, batch_size):
    env = small_env(name, batch_size=batch_size)
    check_env_specs(env, seed=0, break_when_any_done="both")


def test_default_env_matches_the_paper_setup():
    env = torchrl_fluid.make_env("Scoop2D", batch_size=1, seed=0)
    td = env.reset()
    assert td["velocity"].shape == (1, 2, 128, 128)
    assert td["balls"].shape == (1, 5, 6) and bool(td["ball_mask"].all())
    assert int(td["sim_params", "resolution"]) == 128 and env.max_steps == 150
    # the spoon starts above the water
    assert float(td["spoon"][0, 1]) > float(td["sim_params", "pool_box"][0, 3])
    p = td["sim_params"]
    assert 10 <= float(p["gravity"]) <= 70 and 500 <= float(p["stiffness"]) <= 1000
    assert ((p["density_ratio"] >= 0.625) & (p["density_ratio"] <= 1.25)).all()
    nxt = env.step(td.set("action", torch.zeros(1, 3)))["next"]
    assert torch.isfinite(nxt["velocity"]).all() and nxt["velocity"].abs().max() > 0


def random_actions(steps, batch_size, seed):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(steps, batch_size, 3, generator=g) * 2 - 1


def replay(env, actions, seed, task=None):
    env.set_seed(seed)
    env.set_task(task)
    td = env.reset()
    out = []
    for a in actions:
        td.set("action", a.clone())
        td = env.step(td)
        out.append(td.clone())
        td = td["next"]
    return stack(out)


def test_same_seed_same_rollout_other_seed_other_rollout():
    env = small_env()
    actions = random_actions(12, 4, seed=0)
    a = replay(env, actions, seed=7)
    b = replay(env, actions, seed=7)
    c = replay(env, actions, seed=8)
    for key in ("balls", "spoon", "velocity", "reward"):
        assert torch.equal(a["next", key], b["next", key]), key
    assert not torch.equal(a["next", "balls"], c["next", "balls"])
    assert not torch.equal(a["next", "sim_params", "gravity"], c["next", "sim_params", "gravity"])


def test_partial_reset_changes_only_flagged_scenes():
    env = small_env(seed=1)
    actions = random_actions(6, 4, seed=1)

    def run(partial: bool):
        env.set_seed(1)
        td = env.reset()
        for a in actions[:5]:
            td = env.step(td.set("action", a))["next"]
        before = td.clone()
        if partial:
            # as a collector does: the last step's data with the "_reset" flags
            td = env.reset(td.clone().set("_reset", torch.tensor([[False], [True], [False], [False]])))
        after = td.clone()
        return before, after, env.step(td.set("action", actions[5]))["next"]

    _, _, reference = run(False)
    before, after, nxt = run(True)
    keep = torch.tensor([0, 2, 3])
    for key in ("balls", "spoon", "velocity", "task", "step_count", ("sim_params", "gravity")):
        assert torch.equal(after[key][keep], before[key][keep]), key
    assert int(after["step_count"][1]) == 0 and int(before["step_count"][1]) == 5
    assert not torch.equal(after["balls"][1], before["balls"][1])
    # the untouched scenes keep evolving exactly as without the reset
    for key in ("balls", "spoon", "velocity"):
        assert torch.equal(nxt[key][keep], reference[key][keep]), key


_ROLLOUTS = {}


def scripted_rollout(env, steps, seed):
    """A scripted rollout, shared between tests (cached per env and arguments)."""
    key = (id(env), steps, seed)
    if key not in _ROLLOUTS:
        _ROLLOUTS[key] = _scripted_rollout(env, steps, seed)
    return _ROLLOUTS[key]


def _scripted_rollout(env, steps, seed):
    env.set_seed(seed)
    policy = ScriptedScoopPolicy.from_env(env)
    td = env.reset()
    out = []
    for _ in range(steps):
        td = env.step(policy(td))
        out.append(td.clone())
        td = td["next"]
    return stack(out)


@pytest.mark.parametrize("name", ["Scoop2D", "TargetedScoop2D"])
def test_pure_reward_equals_env_reward_for_own_and_other_task(name):
    env = small_env(name)
    roll = scripted_rollout(env, 90, seed=4)
    rewards = roll["next", "reward"]
    assert (rewards != 0).any(), "the scripted rollout should scoop something, or this test proves little"
    recomputed = env.reward_fn(roll["next"], roll["next", "task"])
    assert torch.equal(recomputed, rewards)
    # another task on the same trajectory: replay the same actions with that task set
    N = env.num_balls
    other = torch.zeros(N)
    other[torch.tensor([N - 1, N - 2])] = 1.0  # two good balls (valid for both benchmarks)
    if name == "Scoop2D":
        other = torch.zeros(N)
        other[0] = 1.0
    replayed = replay(env, roll["action"], seed=4, task=other)
    assert torch.equal(replayed["next", "balls"], roll["next", "balls"])
    relabeled = env.reward_fn(roll["next"], other.expand(roll.shape[0], 4, N))
    assert torch.equal(relabeled, replayed["next", "reward"])
    assert not torch.equal(relabeled, rewards)


def test_targeted_task_draw_and_user_task():
    env = small_env("TargetedScoop2D", seed=2)
    td = env.reset()
    assert td["task"].shape == (4, 6)
    assert torch.equal(td["task"].sum(-1), torch.full((4,), 2.0))
    assert len({tuple(t.tolist()) for t in td["task"]}) > 1, "tasks are drawn per episode"
    task = torch.zeros(4, 6)
    task[:, :2] = 1
    td = env.reset(TensorDict(task=task, batch_size=[4]))
    assert torch.equal(td["task"], task)
    env.set_task(torch.tensor([0, 0, 1, 0, 0, 1.0]))
    assert torch.equal(env.reset()["task"][3], torch.tensor([0, 0, 1, 0, 0, 1.0]))


def test_resolutions_drawn_per_episode_without_recompiling():
    env = make_env("Scoop2D", batch_size=4, seed=0, distribution={"resolutions": (64, 80)}, obs_grid=(16, 16))
    td = env.reset()
    compiled = MPMSimulator2D._step_owned._primal.compiled_kernels
    td = env.step(td.set("action", torch.zeros(4, 3)))["next"]
    before = len(compiled)
    seen = set()
    for _ in range(4):
        td = env.reset()
        seen |= set(td["sim_params", "resolution"].tolist())
        td = env.step(td.set("action", torch.zeros(4, 3)))["next"]
        assert td["velocity"].shape == (4, 2, 16, 16)
    assert seen == {64, 80}
    assert len(compiled) == before, "switching resolutions compiled a new kernel"


def test_out_of_range_actions_are_clipped():
    env = small_env()
    a = replay(env, torch.full((3, 4, 3), 7.0), seed=0)
    b = replay(env, torch.full((3, 4, 3), 1.0), seed=0)
    assert torch.equal(a["next", "spoon"], b["next", "spoon"])


@pytest.mark.parametrize("action, message", [
    (torch.zeros(4, 2), r"action must have shape \(4, 3\)"),
    (torch.zeros(4, 3, dtype=torch.int64), "floating-point"),
    (torch.tensor([[0.0, float("nan"), 0.0]] + [[0.0] * 3] * 3), r"finite; scenes \[0\]"),
    (torch.tensor([[0.0] * 3, [float("inf"), 0.0, 0.0]] + [[0.0] * 3] * 2), r"finite; scenes \[1\]"),
])
def test_bad_actions_raise(action, message):
    env = small_env()
    td = env.reset()
    with pytest.raises(ValueError, match=message):
        env.step(td.set("action", action))


def test_bad_tasks_names_and_ranges_raise():
    env = small_env("TargetedScoop2D", batch_size=1)
    with pytest.raises(ValueError, match="exactly 2 good balls"):
        env.set_task(torch.tensor([1.0, 1, 1, 0, 0, 0]))
    with pytest.raises(ValueError, match="0 \\(bad\\) or 1 \\(good\\)"):
        env.set_task(torch.tensor([0.5, 1, 0.5, 0, 0, 0]))
    with pytest.raises(ValueError, match=r"shape \(6,\) or \(1, 6\)"):
        env.set_task(torch.ones(3))
    with pytest.raises(ValueError, match="valid names: \\['Scoop2D', 'TargetedScoop2D'\\]"):
        make_env("Scoop3D")
    with pytest.raises(ValueError, match="valid keys"):
        make_env("Scoop2D", resolution=64)
    # the distribution's options, passed at the top level, get the line that says where they go
    with pytest.raises(ValueError, match=r"'solver' is part of the simulator distribution: "
                                         r"pass distribution=\{\"solvers\": \(\"sph\",\)\}"):
        make_env("Scoop2D", solver="sph")
    with pytest.raises(ValueError, match=r"'resolution' is part of the simulator distribution: "
                                         r"pass distribution=\{\"resolutions\": \(80,\)\}"):
        make_env("Balance3D", resolution=80)
    with pytest.raises(ValueError, match=r"'solver': the 3D benchmarks have one solver"):
        make_env("Balance3D", solver="sph")
    with pytest.raises(ValueError, match="low <= high"):
        make_env("Scoop2D", distribution={"ranges": {"gravity": (50.0, 10.0)}})
    with pytest.raises(ValueError, match="unknown range 'softness'"):
        make_env("Scoop2D", distribution={"ranges": {"softness": (0.0, 1.0)}})
    with pytest.raises(ValueError, match=r"within the valid range \[0.0, 100.0\]"):
        make_env("Scoop2D", distribution={"ranges": {"gravity": (10.0, 500.0)}})
    with pytest.raises(ValueError, match="resolutions must be ints"):
        make_env("Scoop2D", distribution={"resolutions": (8,)})
    with pytest.raises(ValueError, match="unknown solver 'lbm'"):
        make_env("Scoop2D", distribution={"solvers": ("lbm",)})
    with pytest.raises(ValueError, match="num_bad must be an int"):
        make_env("TargetedScoop2D", num_bad=20)


def test_diverged_scene_ends_its_episode_with_a_logged_reason(caplog):
    env = small_env(seed=0)
    td = env.reset()
    sim = env.pool.simulator(1)
    sim.v[1, 0] = [float("nan"), float("nan")]  # poison one particle of scene 1
    with caplog.at_level(logging.WARNING, logger="torchrl_fluid.envs"):
        out = env.step(td.set("action", torch.zeros(4, 3)))["next"]
    assert out["truncated"].flatten().tolist() == [False, True, False, False]
    assert out["done"].flatten().tolist() == [False, True, False, False]
    assert out["diverged"].flatten().tolist() == [False, True, False, False]
    for key in ("velocity", "balls", "spoon", "reward"):
        assert torch.isfinite(out[key]).all(), key
    assert env.divergences and env.divergences[-1]["scene"] == 1
    assert "non-finite" in env.divergences[-1]["reason"]
    assert "scene 1 diverged" in caplog.text and "gravity" in caplog.text
    # the collector resets it and it lives again
    fresh = env.reset(out.clone().set("_reset", out["done"].clone()))
    nxt = env.step(fresh.set("action", torch.zeros(4, 3)))["next"]
    assert not bool(nxt["diverged"].any())


def test_task_reorder_and_trajectory_her_on_targeted_scoop():
    from torchrl.envs import TransformedEnv

    from torchrl_fluid.data import TrajectoryHER
    from torchrl_fluid.transforms import TaskReorder

    env = small_env("TargetedScoop2D")
    # the task representation as an env transform: good balls first, specs intact
    tenv = TransformedEnv(env, TaskReorder())
    td = tenv.reset()
    assert torch.equal(td["task"][:, :2], torch.ones(4, 2)) and torch.equal(td["task"][:, 2:], torch.zeros(4, 4))
    check_env_specs(tenv, seed=0, break_when_any_done="both")
    # trajectory HER with the env's own reward function: relabeled rewards are the env's rewards
    roll = scripted_rollout(env, 90, seed=4)
    trajs = roll.transpose(0, 1).contiguous()  # (scenes, steps)
    # give each trajectory a task under which what it scooped is bad: HER should find better ones.
    # Its rewards are the env's under that task (the pure-reward test proves reward_fn == env reward).
    ever_in = trajs["next", "in_spoon"].any(1)  # (scenes, N)
    assert ever_in.any(), "the scripted rollout should scoop something"
    bad_first = torch.argsort(ever_in.float(), dim=-1, stable=True)[:, :2]  # two balls never scooped
    task = torch.zeros(4, 6).scatter_(1, bad_first, 1.0)
    task_t = task[:, None].expand(4, trajs.shape[1], 6).clone()
    trajs.set("task", task_t)
    trajs.set(("next", "task"), task_t.clone())
    trajs.set(("next", "reward"), env.reward_fn(trajs["next"], task_t))
    her = TrajectoryHER(env.reward_fn, num_relabels=6, ball_keys=(), generator=torch.Generator().manual_seed(0))
    new = her.relabel(trajs, torch.ones(trajs.shape, dtype=torch.bool))
    assert new.shape[0] > 0, "some scene scooped a ball, so some other task must pay more"
    old_return = trajs["next", "reward"].sum((1, 2))
    for k in range(new.shape[0]):
        g = new["task"][k, 0]
        assert torch.equal(new["next", "reward"][k], env.reward_fn(new["next"][k], g.expand(trajs.shape[1], -1)))
        # the same trajectory under g pays more than under the task it was collected with
        assert float(new["next", "reward"][k].sum()) > float(old_return.max())


def _layout_td(x, ratio, task, width=0.2, thickness=0.025, radius=0.03):
    """A hand-made TargetedScoop2D reset: one scene, balls at ``x`` with density ratios ``ratio``."""
    n = len(x)
    balls = torch.zeros(1, n, 6)
    balls[0, :, 0] = torch.tensor(x)
    return TensorDict({"balls": balls, "ball_mask": torch.ones(1, n, dtype=torch.bool),
                       "task": torch.tensor([task], dtype=torch.float32),
                       "sim_params": {"ball_radius": torch.full((1, n), radius),
                                      "density_ratio": torch.tensor([ratio]),
                                      "spoon_shape": torch.tensor([[width, 0.08, 0.0, 0.15, thickness]])}},
                      batch_size=[1])


def test_start_layouts_tell_when_one_pass_can_hold_both_good_balls():
    # good balls 0.10 apart, both floating: 0.10 + 2 x 0.03 = 0.16 <= 0.2 - 0.025 fits the bowl
    f = start_layouts(_layout_td([0.30, 0.40, 0.70], [0.8, 0.9, 0.7], [1, 1, 0]))
    assert f["gap"].item() == pytest.approx(0.10, abs=1e-6)
    assert f["both_float"].item() and f["pairable"].item() and not f["bad_between"].item()
    # 0.12 apart: 0.18 > 0.175 no longer fits; a floating bad ball between them is reported
    f = start_layouts(_layout_td([0.30, 0.42, 0.36], [0.8, 0.9, 0.7], [1, 1, 0]))
    assert not f["pairable"].item() and f["bad_between"].item()
    # a good ball heavier than water rests on the floor: not pairable however close; a sunk bad one is not "between"
    f = start_layouts(_layout_td([0.30, 0.38, 0.34], [0.8, 1.1, 1.2], [1, 1, 0]))
    assert not f["both_float"].item() and not f["pairable"].item() and not f["bad_between"].item()
    with pytest.raises(ValueError, match="exactly 2 good balls"):
        start_layouts(_layout_td([0.3, 0.5, 0.7], [0.8, 0.8, 0.8], [1, 0, 0]))


def test_targeted_layout_statistics_cover_the_protocol_episodes():
    env = small_env("TargetedScoop2D")
    stats = targeted_layout_statistics(env, num_simulators=3, trials=2, seed=5)
    assert stats["episodes"] == 6
    for key in ("both_float", "pairable_at_start", "both_float_bad_between"):
        assert 0.0 <= stats[key] <= 1.0
    assert stats["pairable_at_start"] <= stats["both_float"]
    lo, mid, hi = stats["gap_quartiles"]
    assert 0.0 < lo <= mid <= hi < 1.0
    # the same protocol draws the same episodes
    assert targeted_layout_statistics(env, num_simulators=3, trials=2, seed=5) == stats
    layouts = protocol_start_layouts(env, num_simulators=3, trials=2, seed=5)
    assert layouts["pairable"].shape == (3, 2)
    assert float(layouts["both_float"].float().mean()) == pytest.approx(stats["both_float"], abs=1e-4)
    # a result that succeeded everywhere: every episode counted once, in exactly one group
    everywhere = EvaluationResult("success", torch.ones(3, 2))
    groups = successes_by_layout(everywhere, layouts)
    assert sum(g["episodes"] for g in groups.values()) == 6
    assert all(g["successes"] == g["episodes"] for g in groups.values())
    assert groups["pairable_at_start"]["episodes"] == int(layouts["pairable"].sum())
    with pytest.raises(ValueError, match="same protocol"):
        successes_by_layout(EvaluationResult("success", torch.ones(2, 3)), layouts)
