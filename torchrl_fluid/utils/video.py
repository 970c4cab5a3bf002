"""Write frames as PNG, MP4 or GIF, atomically (a crash never leaves half a file).

MP4 goes through imageio's bundled ffmpeg (imageio-ffmpeg ships its binary in
the wheel, so nothing is downloaded at run time); GIF and PNG through Pillow.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from .atomic import atomic_path

VIDEO_SUFFIXES = (".mp4", ".gif")


def _as_uint8(frame) -> np.ndarray:
    arr = frame.numpy() if hasattr(frame, "numpy") else np.asarray(frame)
    if arr.ndim != 3 or arr.shape[-1] != 3:
        raise ValueError(f"a frame must be (H, W, 3); got shape {arr.shape}")
    if arr.dtype != np.uint8:
        arr = np.clip(arr, 0, 255).astype(np.uint8)
    return arr



def save_png(frame, path) -> Path:
    """Save one (H, W, 3) frame as a PNG."""
    from PIL import Image

    path = Path(path)
    with atomic_path(path) as tmp:
        Image.fromarray(_as_uint8(frame)).save(tmp, format="PNG")
    return path


def save_video(frames: Sequence, path, fps: int = 30) -> Path:
    """Save frames as ``.mp4`` (H.264 via ffmpeg) or ``.gif``; returns the path written."""
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(f"video path must end in one of {VIDEO_SUFFIXES}; got {path.name!r}")
    if len(frames) == 0:
        raise ValueError("no frames to write")
    if not (isinstance(fps, (int, float)) and fps > 0):
        raise ValueError(f"fps must be > 0; got {fps!r}")
    arrays = [_as_uint8(f) for f in frames]
    with atomic_path(path) as tmp:
        if path.suffix.lower() == ".gif":
            from PIL import Image

            images = [Image.fromarray(a) for a in arrays]
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
        else:
            import imageio.v2 as imageio

            h, w = arrays[0].shape[:2]
            # H.264 with yuv420p needs even sizes
            arrays = [a[: h - h % 2, : w - w % 2] for a in arrays]
            with imageio.get_writer(tmp, format="FFMPEG", fps=fps, codec="libx264", pixelformat="yuv420p", macro_block_size=1) as writer:
                for a in arrays:
                    writer.append_data(a)
    return path
