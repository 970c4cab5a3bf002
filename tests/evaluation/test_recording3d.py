"""Frames and videos of the 3D benchmarks: ``env.render`` draws the 3D scene where it is, and
``record_episode`` writes an MP4 that decodes to the rendered frames, in which the balls fall.

Balance3D at resolution 40 (40x24x16 cells of 4 cm, balls of 6 cm) with the cuboid's faces off and
zero flux: no water is emitted and the spouts stay at rest, so only the balls move, in free fall."""
import imageio.v2 as imageio
import numpy as np
import pytest
import torch

from torchrl_fluid.envs import make_env
from torchrl_fluid.evaluation import record_episode
from torchrl_fluid.sim.core.palette import BACKGROUND, ball_colour

SMALL = dict(distribution={"resolutions": (40,), "fixed": {"ball_radius": 0.06}})
DOMAIN = (1.6, 0.96, 0.64)  # the paper's box, metres
SIZE = 128  # frame width: 80 px per metre, a 6 cm ball is 4.8 px in radius
STEPS, EVERY = 50, 10  # 0.2 s of control steps of 0.004 s; a frame every 10 steps


@pytest.fixture(scope="module")
def env():
    return make_env("Balance3D", batch_size=1, seed=0, max_steps=STEPS, cuboid_enabled=False, **SMALL)


def _still_spouts_no_flux(td):
    """Zero accelerations (Table 10's bounds are symmetric) and out-flux 0: only gravity acts."""
    a = torch.zeros(1, 2, 4)
    a[..., 3] = -1.0
    return td.set("action", a.reshape(1, 8))


def _pixel(frame, x, v):
    """(row, column) of the point at x (right) and v (up: y in the front view, z in the top view), metres."""
    H, W = frame.shape[:2]
    sc = W / DOMAIN[0]
    return int(H - v * sc), int(x * sc)


def _disc_mask(shape, centres, radius_px):
    H, W = shape[:2]
    rows, cols = np.mgrid[0:H, 0:W]
    mask = np.zeros((H, W), bool)
    for r, c in centres:
        mask |= (rows - r) ** 2 + (cols - c) ** 2 <= radius_px ** 2
    return mask


def test_render_draws_each_ball_where_it_is_in_front_and_top_views(env):
    td = env.reset()
    front = env.render(0, size=SIZE)
    top = env.render(0, size=SIZE, view="top")
    assert isinstance(front, np.ndarray) and front.dtype == np.uint8
    assert front.shape == (round(SIZE * 0.96 / 1.6), SIZE, 3) and top.shape == (round(SIZE * 0.64 / 1.6), SIZE, 3)
    for k, ball in enumerate(td["balls"][0]):
        x, y, z = ball[:3].tolist()
        colour = np.array(ball_colour(k), float)
        for frame, v, axis in ((front, y, 1), (top, z, 2)):
            r, c = _pixel(frame, x, v)
            # the sphere's centre is lit at 0.935 of the ball's colour (render_frame_3d's shading)
            assert np.abs(frame[r, c].astype(float) - 0.935 * colour).max() < 30, (k, axis, frame[r, c], colour)
    # far from every ball, spout and wall: the background
    r, c = _pixel(front, 0.3, 0.85)
    assert np.abs(front[r, c].astype(int) - np.array(BACKGROUND)).max() <= 2
    with pytest.raises(ValueError, match="view must be one of"):
        env.render(0, size=SIZE, view="back")
    with pytest.raises(ValueError, match=r"scene must lie in \[0, 0\]"):
        env.render(1)


def test_record_episode_writes_an_mp4_of_the_falling_balls(env, tmp_path, monkeypatch):
    frames = []
    render = env.render

    def keep(scene=0, size=SIZE, **kwargs):
        frames.append(render(scene, size=size, **kwargs))
        return frames[-1]

    monkeypatch.setattr(env, "render", keep)
    path, rollout = record_episode(env, _still_spouts_no_flux, tmp_path / "fall.mp4", frame_every=EVERY, size=SIZE,
                                   fps=10)
    assert path == tmp_path / "fall.mp4" and path.stat().st_size > 0
    assert rollout.shape == (STEPS, 1) and int(rollout["next", "step_count"][-1]) == STEPS
    assert bool(rollout["next", "truncated"][-1].all())  # the episode ran to max_steps
    assert len(frames) == 1 + STEPS // EVERY  # the reset's and every 10th step's

    # the file decodes to those frames: the count, the size (H.264 needs even sides: 77 rows -> 76)
    with imageio.get_reader(path, format="FFMPEG") as reader:
        decoded = [np.asarray(f) for f in reader]
    H, W = frames[0].shape[:2]
    assert len(decoded) == len(frames)
    assert all(d.shape == (H - H % 2, W - W % 2, 3) for d in decoded)
    # ... in order: each decoded frame is nearest (mean absolute difference) to the one rendered at its time
    err = np.array([[np.abs(d.astype(float) - f[: H - H % 2, : W - W % 2]).mean() for f in frames] for d in decoded])
    assert err.diagonal().max() < 3.0 and (err.argmin(1) == np.arange(len(frames))).all(), err.round(2)

    # free fall: no water, spouts at rest; each ball drops g t^2 / 2 in t = 0.2 s (to 1%: semi-implicit Euler
    # over the substeps gains 0.3%) and keeps its x, z
    start = rollout[0]["balls"][0, :, :3]
    end = rollout[-1]["next", "balls"][0, :, :3]
    g = float(rollout[0]["sim_params", "gravity"][0])
    t = STEPS * 0.004
    drop = start[:, 1] - end[:, 1]
    assert torch.allclose(drop, torch.full_like(drop, 0.5 * g * t * t), rtol=0.01), (drop, 0.5 * g * t * t)
    assert torch.allclose(end[:, [0, 2]], start[:, [0, 2]], atol=1e-4)
    assert 0.5 * g * t * t > 2 * 0.06  # more than a diameter: start and end discs do not overlap

    # in the frames, each ball has left its start position for its end position, and nothing else changed
    first, last = frames[0], frames[-1]
    radius_px = 0.06 * W / DOMAIN[0]
    for k in range(start.shape[0]):
        colour = 0.935 * np.array(ball_colour(k), float)
        r0, c0 = _pixel(first, start[k, 0], start[k, 1])
        r1, c1 = _pixel(last, end[k, 0], end[k, 1])
        assert np.abs(first[r0, c0] - colour).max() < 30 and np.abs(last[r1, c1] - colour).max() < 30
        assert np.abs(last[r0, c0].astype(int) - np.array(BACKGROUND)).max() <= 2
    changed = (first != last).any(-1)
    centres = [_pixel(first, p[0], p[1]) for p in torch.cat([start, end])]
    assert changed.sum() > 0 and not (changed & ~_disc_mask(first.shape, centres, radius_px + 2)).any()


def test_record_episode_of_the_music_player(tmp_path):
    """The music player's keys and strainer are recorded too.

    Juggle3D's scene is Balance3D's, drawn by the same renderer, so it needs no case of its own.
    """
    # its scripts must fit the episode: a first note at 0 s whose 0.15 s window closes by step 30
    name, steps = "MusicPlayer3D", 30
    env = make_env(name, batch_size=1, seed=0, max_steps=steps, note_start=0.0, **SMALL)
    gen = torch.Generator().manual_seed(0)

    def random_policy(td):
        return td.set("action", torch.rand(1, env.action_spec.shape[-1], generator=gen) * 2 - 1)

    path, rollout = record_episode(env, random_policy, tmp_path / f"{name}.mp4", size=64)
    with imageio.get_reader(path, format="FFMPEG") as reader:
        decoded = [np.asarray(f) for f in reader]
    assert rollout.shape == (steps, 1) and len(decoded) == steps + 1
    assert decoded[0].shape == (38, 64, 3) and decoded[0].std() > 0
