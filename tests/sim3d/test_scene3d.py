"""The benchmark scene at the smallest grid: note keys, strainer, cuboid, long random runs, rendering."""
import math

import pytest
import torch

from torchrl_fluid.sim import SceneParams3D, TABLE10_ACCELERATION_BOUNDS
from torchrl_fluid.sim.core.palette import ball_colour
from torchrl_fluid.utils.video import save_video

from .helpers3d import STRAINER

G = 10.0


def _params(n=2, num_balls=1, **kw):
    kw.setdefault("gravity", G)
    return SceneParams3D.default(n, max_balls=3, num_balls=num_balls, ball_radius=0.08, **kw)


def test_ball_thrown_up_hits_one_key_once_at_the_right_time_and_strainer_catches_it(scene_sim):
    sim = scene_sim
    r = 0.08
    keys = sim.cfg.key_boxes
    assert len(keys) == 7 and all(keys[k][3] < keys[k + 1][0] for k in range(6))  # along x, left to right
    x0, y0, z0, x1, y1, z1 = keys[2]
    xc = 0.5 * (x0 + x1)
    p = _params()
    start_y, v0 = 0.4, 3.0
    pos = torch.zeros(2, 3, 3)
    pos[:, 0] = torch.tensor([xc, start_y, 0.32])
    pos[1, 0] = torch.tensor([1.3, STRAINER + r + 1e-3, 0.32])  # scene 1: a ball resting on the strainer
    vel = torch.zeros(2, 3, 3)
    vel[0, 0, 1] = v0
    p.ball_position, p.ball_velocity = pos, vel
    sim.reset(p)
    cmd = torch.zeros(2, 2, 4)
    cmd[1, :, 3] = 1.0  # scene 1: both spouts at full flux, straight up through the strainer
    hits, times, lowest, above = torch.zeros(7, dtype=torch.long), [], [], 0
    y_rest = []
    for step in range(250):  # 1 s
        sim.step(cmd)
        st = sim.state(grid=False)
        kh = st.key_hits[0, :, 0]
        hits += kh
        if kh.any():
            times.append(float(st.key_hit_time[0, int(torch.nonzero(kh)[0]), 0]))
        lowest.append(float(st.balls[0, 0, 1]) - r)
        y_rest.append(float(st.balls[1, 0, 1]))
        if step == 150:
            x, _, mask = sim.particles()
            above = int(((x[1, :, 1] > STRAINER + sim.dx) & mask[1]).sum())
    # one hit, on the key under the ball, when ballistics says the top of the ball reaches it
    assert hits.tolist() == [0, 0, 1, 0, 0, 0, 0]
    rise = (y0 - r) - start_y
    t_hit = (v0 - math.sqrt(v0 * v0 - 2 * G * rise)) / G
    assert abs(times[0] - t_hit) < sim.cfg.control_dt, (times, t_hit)
    # it falls back and the strainer holds it: it never passes below the mesh and comes to rest on it
    assert min(lowest) > STRAINER - 0.25 * sim.dx
    assert abs(lowest[-1] - STRAINER) < 0.25 * sim.dx
    assert st.contacts[0, 0, 3]
    # scene 1: the jets pass up through the strainer and fall back through it to the drain,
    # while the ball on the strainer stays on it
    st = sim.state(grid=False)
    assert above > 100
    assert st.recycled[1] > 10  # water that rose through the mesh came back down through it to the drain
    assert int(st.particle_count[1]) == int(st.emitted[1] - st.recycled[1])
    assert min(y_rest) > STRAINER + r - 0.25 * sim.dx and abs(y_rest[-1] - (STRAINER + r)) < 0.5 * sim.dx


def test_cuboid_bounces_the_balls_inside_it_and_can_be_removed(scene_sim):
    sim = scene_sim
    p = _params(gravity=0.0)
    box = torch.tensor([0.4, 0.3, 0.1, 1.2, 0.7, 0.54])
    p.cuboid = box.expand(2, 6).clone()
    p.cuboid_enabled = torch.tensor([True, False])  # training scene / test scene
    pos = torch.zeros(2, 3, 3)
    pos[:, 0] = torch.tensor([0.8, 0.5, 0.32])
    vel = torch.zeros(2, 3, 3)
    vel[:, 0] = torch.tensor([3.0, 0.0, 0.0])
    p.ball_position, p.ball_velocity = pos, vel
    sim.reset(p)
    xs, hit = [], torch.zeros(2, dtype=torch.bool)
    for _ in range(60):  # 0.24 s: 0.72 m of travel at 3 m/s, the face is 0.32 m away
        sim.step(torch.zeros(2, 2, 4))
        st = sim.state(grid=False)
        xs.append(st.balls[:, 0, 0])
        hit |= st.contacts[:, 0, 2]
    xs = torch.stack(xs)
    assert xs[:, 0].max() <= 1.2 - 0.08 + 1e-3 and xs[-1, 0] < xs[:, 0].max() - 0.05  # bounced back off the +x face
    assert st.balls[0, 0, 7] < 0 and abs(float(st.balls[0, 0, 7])) == pytest.approx(3.0 * sim.cfg.restitution, rel=0.05)
    assert hit.tolist() == [True, False]
    assert st.in_cuboid.tolist() == [[True, False, False], [False, False, False]]
    assert xs[-1, 1] > 1.2  # without the cuboid the ball flies on


def test_1000_random_spout_steps_stay_finite_with_bounded_particles(scene_sim):
    sim = scene_sim
    g = torch.Generator().manual_seed(0)
    sim.reset(SceneParams3D.sample(2, generator=g, max_balls=3, num_balls=3, ball_radius=0.08), generator=g)
    lo = torch.tensor(TABLE10_ACCELERATION_BOUNDS[0])
    hi = torch.tensor(TABLE10_ACCELERATION_BOUNDS[1])
    counts = []
    for k in range(100):
        cmd = torch.rand(2, 2, 4, generator=g)
        cmd[..., :3] = lo + (hi - lo) * cmd[..., :3]
        sim.step(cmd, n_steps=10)  # 100 x 10 = 1000 control steps, 4 s
        st = sim.state(grid=False)
        counts.append(st.particle_count)
        assert not st.diverged.any()
        assert all(torch.isfinite(v).all() for v in st.to_dict().values() if v.is_floating_point())
    counts = torch.stack(counts)
    x, v, mask = sim.particles()
    assert torch.isfinite(x[mask]).all() and torch.isfinite(v[mask]).all()
    assert (counts <= sim.P).all() and (counts[-20:] > 0).all()
    st = sim.state(grid=True)
    # recycling: many more particles were emitted than the slots hold, and the books balance
    assert (st.emitted > 1.2 * sim.P).all() and (st.recycled > 0.5 * sim.P).all()
    assert torch.equal(st.particle_count, st.emitted - st.recycled)
    # spouts stayed within Table 10's bounds, balls inside the box
    q = st.spouts[..., :3]
    plo, phi = (torch.tensor(b) for b in sim.cfg.position_bounds)
    assert ((q >= plo - 1e-5) & (q <= phi + 1e-5)).all()
    b = st.balls[st.ball_mask][:, :3]
    assert (b >= torch.tensor(sim.wall_lo) - 1e-3).all() and (b <= torch.tensor(sim.wall_hi) + 1e-3).all()
    quat = st.balls[st.ball_mask][:, 3:7]
    assert torch.allclose(quat.norm(dim=-1), torch.ones(len(quat)), atol=1e-4)
    assert torch.isfinite(st.grid_velocity).all() and st.grid_velocity.abs().max() > 0.5


def test_render_frames_and_videos(scene_sim, tmp_path):
    sim = scene_sim
    p = _params(num_balls=2)
    pos = torch.zeros(2, 3, 3)
    pos[:, 0] = torch.tensor([0.6, 0.5, 0.32])
    pos[:, 1] = torch.tensor([1.2, 0.5, 0.32])
    p.ball_position = pos
    sim.reset(p)
    cmd = torch.zeros(2, 2, 4)
    cmd[..., 3] = 1.0
    frames = []
    for _ in range(6):
        sim.step(cmd, n_steps=5)
        frames.append(sim.render(0, size=160))
    f = frames[-1]
    assert f.shape == (96, 160, 3) and f.dtype == torch.uint8
    st = sim.state(grid=False)
    sc = 160 / 1.6

    def pixel(x, y):
        return f[96 - 1 - int(y * sc), int(x * sc)].int()

    for k in range(2):  # each ball in its colour at its centre (shaded between 35% and 110%)
        c = torch.tensor(ball_colour(k))
        got = pixel(float(st.balls[0, k, 0]), float(st.balls[0, k, 1]))
        assert (got - c * 0.8).abs().max() < 90, (got, c)
    # water above the left nozzle, the keys along the top
    nozzle = st.spout_position[0, 0]
    wat = pixel(float(nozzle[0]), float(nozzle[1]) + 0.12)
    assert wat[2] > wat[0] + 40  # blue
    kb = sim.cfg.key_boxes[3]
    key = pixel(0.5 * (kb[0] + kb[3]), 0.5 * (kb[1] + kb[4]))
    assert (key > 180).all()
    top = sim.render(0, size=160, view="top")
    assert top.shape == (64, 160, 3)
    with pytest.raises(ValueError, match="view must be one of"):
        sim.render(0, view="oblique")
    with pytest.raises(ValueError, match="scene must be"):
        sim.render(5)
    for suffix in (".mp4", ".gif"):
        path = save_video(frames, tmp_path / f"spouts{suffix}", fps=10)
        assert path.exists() and path.stat().st_size > 1000


def test_default_reset_fills_the_scene_with_balls_in_the_air(scene_sim):
    """reset() without parameters: three balls in the air, spouts along x pointing up, no water yet."""
    sim = scene_sim
    sim.reset()
    st = sim.state(grid=False)
    assert st.ball_mask.all() and (st.ball_radius >= 1.5 * sim.dx - 1e-6).all()
    b = st.balls[..., :3]
    d = (b[:, :, None] - b[:, None]).norm(dim=-1) + torch.eye(3) * 10
    assert (d > 2 * st.ball_radius[:, :, None] - 1e-5).all()  # no overlaps
    assert (b[..., 1] > STRAINER + st.ball_radius).all()
    assert torch.allclose(st.spouts[..., 2], torch.full((2, 2), math.pi / 2))
    assert (st.spouts[:, 0, 0] < st.spouts[:, 1, 0]).all() and (st.particle_count == 0).all()
    sim.step(torch.zeros(2, 2, 4), n_steps=5)  # free fall with nothing emitted
    st2 = sim.state(grid=False)
    t = float(st2.time[0])
    assert torch.allclose(st2.balls[..., 1], b[..., 1] - 0.5 * 10.0 * t * t, atol=2e-3)
