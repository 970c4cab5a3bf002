"""Atomic writes: a failed write leaves the previous file whole, a finished one has the usual mode."""
import os
import stat

import pytest
import torch

from torchrl_fluid.utils.atomic import atomic_path, save_atomic, write_text_atomic


def test_a_failed_write_leaves_the_previous_file_and_no_temporary(tmp_path):
    target = tmp_path / "results.json"
    write_text_atomic(target, "old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed mid-write")
    assert target.read_text() == "old"
    assert sorted(os.listdir(tmp_path)) == ["results.json"]


def test_written_files_get_the_mode_of_a_plain_open_not_a_private_one(tmp_path):
    umask = os.umask(0)
    os.umask(umask)
    write_text_atomic(tmp_path / "a.md", "x")
    save_atomic({"w": torch.ones(2)}, tmp_path / "b.pt")
    for name in ("a.md", "b.pt"):
        assert stat.S_IMODE(os.stat(tmp_path / name).st_mode) == 0o666 & ~umask
    assert torch.equal(torch.load(tmp_path / "b.pt")["w"], torch.ones(2))
