"""MusicPlayer3D over the 3D simulator: TorchRL and gymnasium compliance, seeding, scripts (given, drawn, online),
the pure reward (on a rollout, relabelled, by hand) and a ball thrown onto a key that counts in the hit rate.

Two envs are built once per module at resolution 40 (40x24x16 cells of 4 cm in the paper's 1.6 x 0.96 x 0.64 m box;
balls of 6 cm, the coarsest grid's 1.5 cells). That grid holds the scene: the keys' bottom faces at 0.74 m under the
ceiling's face at 0.86 m, the strainer at 0.2 m above the nozzles at 0.14 m."""
import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

import torchrl_fluid
from torchrl_fluid.envs import MELODIES, MUSIC_REWARD, MusicPlayer3D, MusicScript, load_melody, make_env, music_reward
from torchrl_fluid.envs.music import default_key_centres

from .spout_actions import random_spout_actions as _actions

SMALL = dict(distribution={"resolutions": (40,), "fixed": {"ball_radius": 0.06}})
R = 0.06
KEY_X = default_key_centres(40)[:, 0]
MI, FA, SOL = 2, 3, 4
V0, Y0 = 3.0, 0.45  # the thrown ball: from 0.45 m straight up at 3 m/s


@pytest.fixture(scope="module")
def env4():
    return make_env("MusicPlayer3D", batch_size=4, seed=0, **SMALL)


@pytest.fixture(scope="module")
def gym_env():
    return gym.make("torchrl_fluid/MusicPlayer3D-v0", max_steps=30, note_start=0.02, **SMALL)


@pytest.fixture(scope="module")
def env1(gym_env):
    """The gymnasium env's one-scene TorchRL env (one simulator build for both)."""
    return gym_env.unwrapped.env


def _run(env, actions, td):
    out = []
    for a in actions:
        td = env.step(td.set("action", a))["next"]
        out.append(td.clone())
    return out


# scene 0 plays Mi then Sol; scene 1 a Fa (the thrown ball hits Mi: wrong key); scene 2 a late Mi (the hit is early);
# scene 3 a Mi for the ball left of the key, lower than the thrown one (the target), while the thrown one hits Mi
THROW_SCRIPTS = [MusicScript.from_notes(["Mi", "Sol"], [0.1, 0.3]), MusicScript.from_notes(["Fa"], [0.1]),
                 MusicScript.from_notes(["Mi"], [0.3]), MusicScript.from_notes(["Mi"], [0.1])]


def _throw_reset(env, scripts=THROW_SCRIPTS, seed=21):
    """Reset with slot 1 thrown straight up under Mi, the others at rest out of the keys' way."""
    start = torch.tensor([[0.2, 0.3, 0.25], [float(KEY_X[MI]), Y0, 0.3], [1.3, 0.35, 0.35]]).repeat(4, 1, 1)
    start[3, 0] = torch.tensor([float(KEY_X[MI]) - 0.14, 0.3, 0.25])
    vel = torch.zeros(4, 3, 3)
    vel[:, 1, 1] = V0
    env.set_seed(seed)
    return env.reset(TensorDict({"ball_start": start, "ball_start_velocity": vel,
                                 **MusicPlayer3D.script_entries(scripts)},
                                batch_size=[4]))


def _r_sep(balls, target):
    """-0.05 sum over the other balls of the x-z distance to the arena's corner away from the target ball."""
    total = 0.0
    tx, tz = float(balls[target, 0]), float(balls[target, 2])
    for j in range(3):
        if j == target:
            continue
        x, z = float(balls[j, 0]), float(balls[j, 2])
        dx = x - 0.03 if x < tx else 1.55 - x
        dz = z - 0.03 if z < tz else 0.59 - z
        total += math.hypot(dx, dz)
    return -0.05 * total


def test_check_env_specs_b1_and_b4(env1, env4):
    check_env_specs(env1, seed=0)
    check_env_specs(env4, seed=0)
    td = env4.reset()
    assert td["key_hits"].shape == (4, 7, 3) and td["key_hit_time"].shape == (4, 7, 3)
    for key in ("note_key", "note_time", "note_x", "target_ball", "hit_rate", "notes_right", "notes_done"):
        assert td[key].shape == (4, 1), key
    # the default: random scripts from 0.8 s, Table 10's 1000 steps of 0.006 s, a strainer above the nozzles
    assert env4.max_steps == 1000 and env4.control_dt == 0.006 and env4.pool.cfg.strainer_height == 0.2
    assert env4.pool.cfg.nozzle_height < 0.2 < env4.pool.cfg.key_boxes[0][1]
    assert torch.allclose(td["note_time"], torch.full((4, 1), 0.8))
    assert torch.allclose(td["note_x"].flatten(), KEY_X[td["note_key"].flatten()])
    assert (td["hit_rate"] == 0).all() and (td["notes_done"] == 0).all()
    # three balls at rest, left to right above the spouts, between the strainer and the keys
    balls = td["balls"]
    assert (balls[..., 7:10] == 0).all() and (balls[:, 1:, 0] > balls[:, :-1, 0]).all()
    assert (balls[..., 0] > 0.2).all() and (balls[..., 0] < 1.4).all()
    assert (balls[..., 1] - R > 0.2).all() and (balls[..., 1] + R < 0.74).all()


def test_gymnasium_check_env_on_the_id(gym_env):
    assert torchrl_fluid.GYM_IDS["MusicPlayer3D"] == "torchrl_fluid/MusicPlayer3D-v0"
    check_env(gym_env.unwrapped, skip_render_check=True)
    obs, info = gym_env.reset(seed=2)
    assert gym_env.observation_space.contains(obs) and obs["note_time"].tolist() == pytest.approx([0.02])
    assert set(("note_key", "note_x", "target_ball", "time")) <= set(obs) and "hit_rate" in info
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = gym_env.step(gym_env.action_space.sample())
        steps += 1
        assert np.isfinite(reward)
        if terminated or truncated:
            break
    assert truncated and not terminated and steps == 30
    with pytest.raises(ValueError, match=r"shape \(8,\)"):
        gym_env.step(np.zeros(3, np.float32))


def test_seeded_reset_is_reproducible_and_the_script_does_not_change_the_physics(env4):
    tds = []
    for seed in (3, 3, 4):
        env4.set_seed(seed)
        tds.append(env4.reset())
    scripts = MusicPlayer3D.script_entries([load_melody("twinkle")] * 4)
    env4.set_seed(3)
    given = env4.reset(TensorDict(scripts, batch_size=[4]))
    a, b, c = tds
    for key in ("balls", "note_key", "note_time", "target_ball", ("sim_params", "gravity"),
                ("sim_params", "jet_speed")):
        assert torch.equal(a[key], b[key]), key
    assert not torch.equal(a["balls"], c["balls"]) and not torch.equal(a["sim_params", "gravity"],
                                                                       c["sim_params", "gravity"])
    # the same seed with a given script: the same simulators and start positions, the script's first note
    assert torch.equal(given["balls"], a["balls"]) and torch.equal(given["sim_params", "gravity"],
                                                                   a["sim_params", "gravity"])
    assert (given["note_key"] == 0).all() and torch.allclose(given["note_time"], torch.full((4, 1), 0.8))


def test_fixed_scripts_melodies_and_set_task(env4):
    env4.set_task(["twinkle", "ode_to_joy"])
    try:
        env4.set_seed(0)
        firsts = set()
        for _ in range(3):
            env4.reset()
            for b in range(4):
                n = int(env4.player.lengths[b])
                keys = tuple(env4.player.keys[b, :n].tolist())
                assert keys in (load_melody("twinkle").keys, load_melody("ode_to_joy").keys)
                firsts.add(keys)
        assert len(firsts) == 2  # both melodies drawn in 12 episodes
    finally:
        env4.set_task(None)
    td = env4.reset()
    assert torch.allclose(td["note_time"], torch.full((4, 1), 0.8)) and (env4.player.lengths >= 7).all()  # random again


def test_bad_actions_raise(env4):
    td = env4.reset()
    for action, message in ((torch.zeros(4, 7), r"shape \(4, 8\)"), (torch.full((4, 8), float("nan")), "finite"),
                            (torch.full((4, 8), float("inf")), "finite")):
        with pytest.raises(ValueError, match=message):
            env4.step(td.clone().set("action", action))


@pytest.mark.parametrize("options, message", [
    (dict(cuboid_enabled=False), r"unknown option\(s\) \['cuboid_enabled'\].*'melodies'.*'script'"),
    (dict(num_balls=2), r"unknown option\(s\) \['num_balls'\]"),
    (dict(script="yankee_doodle"), r"unknown melody 'yankee_doodle'; valid: \['c_major_scale'"),
    (dict(script=42), "unknown script 42; valid: None or 'random'"),
    (dict(script=[]), "unknown script"),
    (dict(melodies=[]), "melodies must be a non-empty list of melody names"),
    (dict(melodies="twinkle"), "melodies must be a non-empty list"),
    (dict(script="twinkle", melodies=["twinkle"]), "either script or melodies"),
    (dict(script="twinkle", max_steps=80), r"script 'twinkle' is past the episode.*4.600 s.*0.480 s"),
    (dict(melodies=["ode_to_joy"], max_steps=500), "script 'ode_to_joy' is past the episode"),
    (dict(max_steps=80), r"note_start=0.8 s.*past the episode's 0.480 s"),
    (dict(note_interval=(0.6, 0.3)), "note_interval must be"),
    (dict(note_start=-1.0), "note_start must be"),
    (dict(sim_kwargs={"keys": False}), "needs the note keys"),
    (dict(sim_kwargs={"strainer_height": None}), "needs a strainer"),
    (dict(sim_kwargs={"strainer_height": 0.1}),
     r"between the nozzles \(0.140 m\) and the keys' bottom face \(0.740 m\)"),
    (dict(reward="big"), "reward must be a MusicRewardConfig"),
])
def test_bad_options_and_scripts_at_construction_raise_before_any_build(options, message):
    with pytest.raises(ValueError, match=message):
        make_env("MusicPlayer3D", **{**SMALL, **options})


def test_bad_scripts_and_starts_at_reset_raise(env4):
    def reset(**entries):
        env4.reset(TensorDict(entries, batch_size=[4]))

    def scripts(keys, times):
        return dict(script_keys=torch.tensor([keys] * 4), script_times=torch.tensor([times] * 4, dtype=torch.float32))

    with pytest.raises(ValueError, match="unknown note 9"):
        reset(**scripts([1, 9], [0.5, 1.0]))
    with pytest.raises(ValueError, match="strictly increasing"):
        reset(**scripts([1, 2], [1.0, 0.5]))
    with pytest.raises(ValueError, match="at least one note"):
        reset(**scripts([-1, -1], [0.0, 0.0]))
    with pytest.raises(ValueError, match="followed only by -1 padding"):
        reset(**scripts([1, -1, 2], [0.5, 1.0, 1.5]))
    with pytest.raises(ValueError, match=r"past the episode.*5.950 s"):
        reset(**scripts([1], [5.95]))
    with pytest.raises(ValueError, match="needs both script_keys"):
        reset(script_keys=torch.zeros(4, 2, dtype=torch.int64))
    with pytest.raises(ValueError, match="must be integers"):
        reset(**{**scripts([1], [1.0]), "script_keys": torch.ones(4, 1)})
    with pytest.raises(ValueError, match="not 'task'"):
        reset(task=torch.zeros(4, 1))
    start = torch.tensor([[0.4, 0.4, 0.3], [0.8, 0.4, 0.3], [1.2, 0.4, 0.3]]).repeat(4, 1, 1)
    low = start.clone()
    low[0, 1, 1] = 0.23  # the ball would cross the strainer
    with pytest.raises(ValueError, match=r"between the strainer \(y = 0.200\) and the keys' bottom face \(y = 0.740\)"):
        reset(ball_start=low)
    close = start.clone()
    close[2, 1, 0] = 0.45
    with pytest.raises(ValueError, match="overlapping balls"):
        reset(ball_start=close)
    with pytest.raises(ValueError, match=r"ball_start must be a float tensor of shape \(4, 3, 3\)"):
        reset(ball_start=start[:, :2])
    with pytest.raises(ValueError, match="ball_start_velocity must be finite"):
        reset(ball_start=start, ball_start_velocity=torch.full((4, 3, 3), float("nan")))


def test_a_ball_thrown_onto_a_key_plays_the_note_with_the_hand_computed_reward(env4):
    td = _throw_reset(env4)
    assert td["target_ball"].flatten().tolist() == [1, 1, 1, 0]  # scene 3: the lower ball in Mi's neighbourhood
    assert td["note_key"].flatten().tolist() == [MI, FA, MI, MI]
    rollout = _run(env4, torch.full((80, 4, 8), -1.0), td)  # zero flux: no water, ballistic balls
    g = td["sim_params", "gravity"]
    key_bottom = env4.pool.cfg.key_boxes[0][1]
    hit_steps = []
    for b in range(4):
        hits = torch.stack([t["key_hits"][b] for t in rollout])  # (steps, K, N)
        assert int(hits.sum()) == 1 and int(hits[:, MI, 1].sum()) == 1  # one hit: the thrown ball on Mi
        step = int(hits[:, MI, 1].nonzero()[0, 0])
        hit_steps.append(step)
        t_hit = float(rollout[step]["key_hit_time"][b, MI, 1])
        rise = key_bottom - R - Y0
        expected_t = (V0 - math.sqrt(V0 * V0 - 2 * float(g[b]) * rise)) / float(g[b])
        assert abs(t_hit - expected_t) < env4.control_dt, (b, t_hit, expected_t)
        for i, t in enumerate(rollout):
            balls, target = t["balls"][b], int(t["target_ball"][b])
            expected = _r_sep(balls, target) if int(t["note_key"][b]) >= 0 else 0.0  # no note left: nothing
            if i == step:
                dt = abs(t_hit - float(t["note_time"][b]))
                x_ball = float(balls[1, 0])
                expected += {0: 35.0 - 0.6 * dt,  # right key in the window
                             # wrong key, scaled by the x distance
                             1: -15.0 * abs(x_ball - float(KEY_X[FA])) - 0.6 * dt,
                             2: -10.0,  # early: outside [t* - dt, t* + dt]
                             3: 0.0}[b]  # not the target ball: nothing
            assert float(t["reward"][b]) == pytest.approx(expected, rel=1e-5, abs=1e-6), (b, i)
    final = rollout[-1]
    # Mi right, then Sol missed (0.3 + 0.15 < 0.48 s); the wrong, early and other-ball scenes score nothing
    assert final["notes_right"].flatten().tolist() == [1, 0, 0, 0]
    assert final["notes_done"].flatten().tolist() == [2, 1, 1, 1]
    assert final["hit_rate"].flatten().tolist() == [0.5, 0.0, 0.0, 0.0]
    assert env4.episode_metric(final).tolist() == [0.5, 0.0, 0.0, 0.0]
    # the hit step's tensordict carries the note in force during it; the next one, Sol
    h = hit_steps[0]
    assert int(rollout[h]["note_key"][0]) == MI and int(rollout[h + 1]["note_key"][0]) == SOL
    assert int(rollout[h + 1]["target_ball"][0]) == 2  # no ball near Sol: the nearest in x, the right one
    assert float(rollout[h]["hit_rate"][0]) == 0.5 and float(rollout[h - 1]["hit_rate"][0]) == 0.0
    assert int(rollout[hit_steps[2]]["note_key"][2]) == MI and int(rollout[hit_steps[2] + 1]["notes_done"][2]) == 0


def test_pure_reward_equals_the_env_reward_and_relabelling_replays_another_script(env4):
    actions = _actions(25, 4, seed=1, flux=0.2)
    runs = {}
    for name, scripts in (("A", [MusicScript.from_notes(["Do", "Ti"], [0.3, 0.6])] * 4), ("B", THROW_SCRIPTS)):
        runs[name] = _run(env4, actions, _throw_reset(env4, scripts))
    a_run, b_run = runs["A"], runs["B"]
    assert any(bool(t["key_hits"].any()) for t in b_run)
    assert any(float(t["reward"].abs().max()) > 5 for t in b_run)  # a hit term was paid
    for ta, tb in zip(a_run, b_run):
        assert torch.equal(ta["balls"], tb["balls"]) and torch.equal(ta["key_hits"], tb["key_hits"])  # same physics
        for t in (ta, tb):
            assert torch.equal(music_reward(t), t["reward"]) and torch.equal(env4.reward_fn(t), t["reward"])
        # script A's transitions under script B's per-step task entries pay exactly what B's env paid
        task_b = tb.select("note_key", "note_time", "note_x", "target_ball")
        assert torch.equal(env4.reward_fn(ta, task_b), tb["reward"])
        assert torch.equal(env4.reward_fn(ta, dict(task_b.items())), tb["reward"])
    # another target ball, another note: the reward of the tensordict holding those entries
    changed = 0
    for t in b_run:
        task = {"target_ball": (t["target_ball"] + 1) % 3, "note_key": torch.full((4, 1), FA),
                "note_x": torch.full((4, 1), float(KEY_X[FA]))}
        relabelled = env4.reward_fn(t, task)
        assert torch.equal(relabelled, music_reward(t.clone().update(task)))
        changed += int((relabelled != t["reward"]).sum())
    assert changed > 0 and MUSIC_REWARD.w_right == 35.0


def test_set_script_online_restarts_progress_and_partial_reset(env4):
    td = _throw_reset(env4)
    rollout = _run(env4, torch.full((20, 4, 8), -1.0), td)
    td = rollout[-1]
    assert int(td["notes_right"][0]) == 1 and int(td["notes_done"][0]) == 1
    now = float(td["time"][0])
    env4.set_script(MusicScript.from_notes(["Re", "La"], [0.05, 0.2]), env_ids=[0, 2])
    nxt = env4.step(td.clone().set("action", torch.full((4, 8), -1.0)))["next"]
    # scenes 0 and 2 play the new script from now (times shifted by the time it was set); 1 and 3 go on
    assert nxt["note_key"].flatten().tolist() == [1, -1, 1, MI]  # scene 1's only note was consumed (wrong key)
    assert float(nxt["note_time"][0]) == pytest.approx(now + 0.05)
    assert nxt["notes_done"].flatten().tolist()[0] == 0 and float(nxt["hit_rate"][0]) == 0.0
    assert int(env4.player.lengths[0]) == 2 and int(env4.player.lengths[1]) == 1
    with pytest.raises(ValueError, match=r"past the episode.*5.874 s left after 0.126 s"):
        env4.set_script(MusicScript.from_notes(["Re"], [5.8]), env_ids=[1])
    with pytest.raises(ValueError, match="unknown melody 'jingle'"):
        env4.set_script("jingle")
    with pytest.raises(ValueError, match=r"env_ids must name scenes in \[0, 3\]"):
        env4.set_script("twinkle", env_ids=[4])
    with pytest.raises(ValueError, match=r"one per scene \(2\)"):
        env4.set_script(["twinkle"], env_ids=[0, 1])
    with pytest.raises(ValueError, match="unknown note 'Xi'"):
        env4.set_script(MusicScript.from_notes(["Xi"], [1.0]))
    # a partial reset redraws only scene 1's script (random: first note at 0.8 s) and progress
    before = nxt.clone()
    flags = torch.tensor([[False], [True], [False], [False]])
    after = env4.reset(nxt.clone().set("_reset", flags), select_reset_only=True)
    keep = torch.tensor([0, 2, 3])
    for key in ("note_key", "note_time", "target_ball", "notes_done", "hit_rate", "balls"):
        assert torch.equal(after[key][keep], before[key][keep]), key
    assert float(after["note_time"][1]) == pytest.approx(0.8) and int(after["step_count"][1]) == 0
    assert MELODIES  # the held-out melodies exist for testing
