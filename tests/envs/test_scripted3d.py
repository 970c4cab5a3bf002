"""The hand-designed 3D controllers and the protocol on the 3D benchmarks.

Balance3D at resolution 40 (40x24x16 cells of 4 cm, balls of 6 cm): the scripted controller against
zero flux on the same unseen simulators, the protocol's early stop against a full-length run, and the
evaluation recipe end to end. The controllers' geometry (the juggling schedule, the music carrier)
is checked on hand-made tensordicts, without a simulator.
"""
from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from torchrl_fluid.envs import make_env
from torchrl_fluid.envs.juggle_tasks import swap_targets
from torchrl_fluid.envs.scripted3d import (
    SCRIPTED_3D,
    ScriptedBalancePolicy,
    ScriptedJugglePolicy,
    ScriptedMusicPolicy,
    ZeroFluxPolicy,
)
from torchrl_fluid.evaluation import evaluate, paired_difference

ROOT = Path(__file__).resolve().parents[2]
SMALL = dict(distribution={"resolutions": (40,), "fixed": {"ball_radius": 0.06}})
BOUNDS = dict(acceleration_bounds=((-30.0, -30.0, -20.0), (30.0, 30.0, 20.0)),
              position_bounds=((0.2, 0.1, 1.0), (1.4, 0.54, 2.2)), control_dt=0.004, nozzle_height=0.08)


@pytest.fixture(scope="module")
def balance():
    return make_env("Balance3D", batch_size=4, seed=0, cuboid_enabled=False, max_steps=150, **SMALL)


def test_scripted_balance_keeps_the_balls_up_longer_than_zero_flux_on_the_same_simulators(balance):
    scripted = evaluate(balance, ScriptedBalancePolicy.from_env(balance), num_simulators=4, trials=1, seed=7,
                        label="scripted")
    zero = evaluate(balance, ZeroFluxPolicy(), num_simulators=4, trials=1, seed=7, label="zero flux")
    assert scripted.simulators == zero.simulators  # paired: the same unseen simulators
    d = paired_difference(scripted, zero)
    # every simulator: the scripted controller's first ball leaves the region later than under free fall
    assert d["simulators_above"] == 4, (scripted.values, zero.values)
    # at least 2 control steps (8 ms) more on average, and more than twice the paired standard error
    assert d["mean_difference"] >= 2.0 and d["mean_difference"] > 2 * d["stderr"], d


def test_protocol_stops_once_every_score_is_final_and_the_score_is_the_full_runs(balance):
    calls = []

    def counting(td):
        calls.append(1)
        return ZeroFluxPolicy()(td)

    early = evaluate(balance, counting, num_simulators=4, trials=1, seed=3)
    assert 0 < len(calls) < balance.max_steps  # zero flux: every ball falls out long before 150 steps
    # the same episodes run to the end give the same scores
    balance.metric_settled, kept = (lambda td: torch.zeros(4, dtype=torch.bool)), balance.metric_settled
    try:
        calls.clear()
        full = evaluate(balance, counting, num_simulators=4, trials=1, seed=3)
    finally:
        del balance.metric_settled
    assert balance.metric_settled == kept
    assert len(calls) == balance.max_steps
    assert torch.equal(early.values, full.values)
    assert {"solver", "resolution", "gravity", "stiffness", "jet_speed", "density_ratio"} <= set(early.simulators[0])
    assert early.simulators[0]["solver"] == "mpm3d" and early.simulators[0]["resolution"] == 40


@pytest.fixture(scope="module")
def music():
    """MusicPlayer3D at 40 cells with a strong jet and light balls (jet 5 m/s, balls half water's density, g 9.8)."""
    return make_env("MusicPlayer3D", batch_size=1, seed=0, script="twinkle",
                    distribution={"resolutions": (40,), "fixed": {"ball_radius": 0.06, "jet_speed": 5.0,
                                                                  "density_ratio": 0.5, "gravity": 9.8}})


def test_every_3d_benchmark_has_a_scripted_controller_built_from_its_env(music):
    assert set(SCRIPTED_3D) == {"Balance3D", "Juggle3D", "MusicPlayer3D"}
    policy = SCRIPTED_3D["MusicPlayer3D"].from_env(music)
    assert policy.key_height == pytest.approx(music.key_bottom)
    td = policy(music.reset())
    a = td["action"]
    assert a.shape == (1, 8) and bool(((a >= -1) & (a <= 1)).all())


def test_controllers_refuse_bad_arguments():
    with pytest.raises(ValueError, match="gains must be three numbers"):
        ScriptedBalancePolicy(**BOUNDS, gains=(1.0, -1.0, 0.0))
    with pytest.raises(ValueError, match="acceleration_bounds"):
        ScriptedBalancePolicy(**{**BOUNDS, "acceleration_bounds": ((1, 1, 1), (0, 0, 0))})
    with pytest.raises(ValueError, match="control_dt must be > 0"):
        ScriptedBalancePolicy(**{**BOUNDS, "control_dt": 0.0})
    with pytest.raises(ValueError, match="travel >= 1"):
        ScriptedJugglePolicy(**BOUNDS, travel=0)
    with pytest.raises(ValueError, match="key_height > hold_height > nozzle_height"):
        ScriptedMusicPolicy(**BOUNDS, key_height=0.3, hold_height=0.45)
    with pytest.raises(ValueError, match="one batch dimension"):
        ScriptedBalancePolicy(**BOUNDS)(TensorDict(batch_size=[]))


def test_juggle_schedule_parts_the_swapped_balls_in_depth_and_ends_at_the_swapped_targets():
    policy = ScriptedJugglePolicy(**BOUNDS, wait=10, travel=100, depth=0.1)
    start = torch.tensor([[[0.4, 0.5, 0.3], [0.8, 0.55, 0.3], [1.2, 0.5, 0.3]]])
    swap = torch.tensor([[1, 2]])
    at = lambda step: policy.scheduled_targets(start, swap, torch.tensor([[step]]))  # noqa: E731
    assert torch.equal(at(0), start) and torch.equal(at(10), start)
    mid = at(60)
    assert mid[0, 0].tolist() == start[0, 0].tolist()  # the third ball stays
    assert mid[0, 1, 0].item() == pytest.approx(1.0) and mid[0, 2, 0].item() == pytest.approx(1.0)  # half way
    assert mid[0, 1, 1].item() == pytest.approx(0.525) and mid[0, 2, 1].item() == pytest.approx(0.525)
    assert mid[0, 1, 2].item() == pytest.approx(0.4) and mid[0, 2, 2].item() == pytest.approx(0.2)  # +- depth
    assert torch.allclose(at(110), swap_targets(start, swap), atol=1e-6)
    assert torch.allclose(at(500), swap_targets(start, swap), atol=1e-6)


def _music_td(note_x, target, time, note_time):
    balls = torch.zeros(1, 3, 13)
    balls[0, :, 0] = torch.tensor([0.3, 0.8, 1.3])
    balls[0, :, 1] = 0.4
    balls[0, :, 3] = 1.0
    spouts = torch.zeros(1, 2, 7)
    spouts[0, :, 0] = torch.tensor([0.4, 1.2])
    spouts[0, :, 1] = 0.3
    spouts[0, :, 2] = math.pi / 2
    return TensorDict(spouts=spouts, balls=balls, ball_mask=torch.ones(1, 3, dtype=torch.bool),
                      target_ball=torch.tensor([[target]]), note_x=torch.tensor([[note_x]]),
                      note_time=torch.tensor([[note_time]]), time=torch.tensor([[time]]), batch_size=[1])


def test_music_carrier_is_the_spout_nearer_the_key_and_launches_before_the_note():
    policy = ScriptedMusicPolicy(**BOUNDS, key_height=0.8, hold_height=0.45, lead=0.35)
    flux = lambda td: (policy(td)["action"].reshape(1, 2, 4)[0, :, 3] + 1) / 2  # noqa: E731
    waiting = flux(_music_td(note_x=1.1, target=2, time=0.0, note_time=2.0))
    launching = flux(_music_td(note_x=1.1, target=2, time=1.8, note_time=2.0))
    assert waiting[0] == 0 and launching[0] == 0  # the idle spout sends no water
    assert 0 < waiting[1] < launching[1]  # hold at 0.45 m, then raise the ball toward the keys
    left = flux(_music_td(note_x=0.35, target=0, time=1.8, note_time=2.0))
    assert left[0] > 0 and left[1] == 0  # a key on the left: the left spout carries
    over = flux(_music_td(note_x=0.35, target=-1, time=5.5, note_time=5.0))
    assert torch.equal(over, torch.zeros(2))  # the script is over: no water


def test_evaluate_scripted3d_recipe_writes_paired_results(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, str(ROOT / "recipes" / "evaluate_scripted3d.py"), f"hydra.run.dir={out}",
           "benchmark=Balance3D", "resolutions=[40]", "num_simulators=2", "batch_size=2", "progress=false",
           "+env.max_steps=60", "+env.cuboid_enabled=false", "+env.distribution={fixed: {ball_radius: 0.06}}"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "results.json").read_text())
    labels = [r["label"] for r in summary["results"]]
    assert labels == ["scripted [res40]", "zero flux [res40]"]
    assert summary["paired"] and summary["paired"][0]["a"] == "zero flux [res40]"
    assert (out / "results.md").read_text().count("frames_balanced") >= 2


def test_evaluate_scripted3d_config_check_names_every_bad_value():
    spec = importlib.util.spec_from_file_location("evaluate_scripted3d", ROOT / "recipes" / "evaluate_scripted3d.py")
    recipe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recipe)
    good = dict(benchmark="Balance3D", policies=["scripted"], resolutions=[40], num_simulators=1, trials=1,
                batch_size=1, env={})
    recipe.check(good)
    with pytest.raises(ValueError) as bad:
        recipe.check({**good, "benchmark": "Balance2D", "policies": ["smart"], "resolutions": [0], "trials": 0})
    for message in ("benchmark must be one of", "policies must be", "resolutions must be", "trials must be"):
        assert message in str(bad.value)


def test_a_full_flux_jet_under_a_ball_drives_it_onto_the_key_above(music):
    """The music player is playable: the water alone lifts a ball from its start into a key."""
    env = music
    spout = env.reset()["spouts"][0, 0]
    start = torch.tensor([[[float(spout[0]), 0.32, float(spout[1])], [0.95, 0.32, 0.3], [1.35, 0.32, 0.45]]])
    td = env.reset(TensorDict(ball_start=start, batch_size=[1]))
    action = torch.zeros(1, 2, 4)
    action[..., 3] = -1.0
    action[0, 0, 3] = 1.0  # spout 0 at rest, full flux; spout 1 sends no water
    hits = torch.zeros(7, 3, dtype=torch.long)
    for _ in range(60):  # 0.36 s
        td = env.step(td.set("action", action.reshape(1, 8)))["next"]
        hits += td["key_hits"][0]
    assert hits[:, 0].sum() >= 1, hits  # ball 0 struck a key from below
    assert hits[:, 1:].sum() == 0  # the others, off the jet, did not
