"""Per-phase torch thread counts: set inside the block or for each collected item, restored after."""
import pytest
import torch

from torchrl_fluid.training.threads import iterate_with_threads, torch_threads


def test_torch_threads_sets_the_count_inside_and_restores_it_after_an_error():
    before = torch.get_num_threads()
    other = 1 if before > 1 else 2
    with pytest.raises(RuntimeError, match="inside"):
        with torch_threads(other):
            assert torch.get_num_threads() == other
            raise RuntimeError("inside")
    assert torch.get_num_threads() == before
    with torch_threads(None):
        assert torch.get_num_threads() == before


def test_torch_threads_refuses_a_count_below_one():
    with pytest.raises(ValueError, match="at least 1"):
        with torch_threads(0):
            pass


def test_each_item_is_produced_with_the_collect_count_and_handed_out_with_the_callers():
    before = torch.get_num_threads()
    other = 1 if before > 1 else 2

    def produced():
        for i in range(3):
            yield i, torch.get_num_threads()

    seen = [(item, torch.get_num_threads()) for item in iterate_with_threads(produced(), other)]
    assert seen == [((i, other), before) for i in range(3)]
    assert torch.get_num_threads() == before
