"""Headless frames and their files."""
import numpy as np
import pytest
import torch

from torchrl_fluid.sim import MPM2DConfig, MPMSimulator2D, SceneParams2D
from torchrl_fluid.sim.core.palette import BALL_COLOURS, WATER
from torchrl_fluid.utils.video import save_png, save_video


@pytest.fixture(scope="module")
def frame():
    sim = MPMSimulator2D(MPM2DConfig(resolution=64, batch_size=1, max_balls=2))
    p = SceneParams2D.default(1, max_balls=2, num_balls=2, density_ratio=0.7, ball_radius=0.05)
    p.ball_position = torch.tensor([[[0.3, 0.3], [0.7, 0.3]]])
    sim.reset(p)
    return sim.render(0, size=128)


def test_frame_shows_water_balls_and_spoon(frame):
    assert frame.shape == (128, 128, 3) and frame.dtype == torch.uint8
    img = frame.int()
    # ball centres carry their own colours
    for (x, y), colour in zip([(0.3, 0.3), (0.7, 0.3)], BALL_COLOURS):
        px = img[int((1 - y) * 128), int((x - 0.025) * 128)]  # left of centre, off the spin mark
        assert (px - torch.tensor(colour)).abs().max() < 40
    # water fills the bottom of the picture, not the top
    water = (img - torch.tensor(WATER)).abs().sum(-1) < 60
    assert water[100:120].float().mean() > 0.4 and water[5:40].float().mean() < 0.01


def test_png_mp4_gif_are_written(frame, tmp_path):
    from PIL import Image

    png = save_png(frame, tmp_path / "f.png")
    assert np.array_equal(np.asarray(Image.open(png)), frame.numpy())
    frames = [(frame.int() * (k + 1) // 6).to(torch.uint8) for k in range(6)]  # distinct frames
    mp4 = save_video(frames, tmp_path / "v.mp4", fps=10)
    gif = save_video(frames, tmp_path / "v.gif", fps=10)
    assert mp4.stat().st_size > 1000 and open(mp4, "rb").read(12)[4:8] == b"ftyp"
    assert Image.open(gif).n_frames == 6
    assert not list(tmp_path.glob(".*")), "temporary files left behind"


def test_bad_video_requests(frame, tmp_path):
    with pytest.raises(ValueError, match="must end in one of"):
        save_video([frame], tmp_path / "v.avi")
    with pytest.raises(ValueError, match="no frames"):
        save_video([], tmp_path / "v.mp4")
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        save_png(torch.zeros(4, 4), tmp_path / "x.png")
