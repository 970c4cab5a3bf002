"""torch's intra-op thread count per phase of training: collection and updates may want different ones.

While the simulator steps, Taichi's threads use every core and torch only runs the policy and the
encoders on a few rows; during the updates Taichi is idle and torch's matrix products can use every
core. ``collect_torch_threads`` sets torch's count for the first phase, ``torch_threads`` for the
second (on a 2-core machine the first made no measurable difference: docs/training.md, "Throughput on
a CPU").
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Iterable, Iterator, TypeVar

import torch

T = TypeVar("T")


@contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """torch's intra-op threads set to ``n`` inside the block (``None``: unchanged), restored after it."""
    if n is None:
        yield
        return
    if n < 1:
        raise ValueError(f"torch_threads needs a thread count of at least 1 or None, got {n}")
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def iterate_with_threads(iterable: Iterable[T], n: int | None) -> Iterator[T]:
    """``iterable``'s items, each produced with ``n`` torch threads and handed out with the caller's count.

    For a collector: each batch is collected with ``n`` threads, and what the caller does with it (the
    updates) runs with its own.
    """
    iterator = iter(iterable)
    while True:
        with torch_threads(n):
            try:
                item = next(iterator)
            except StopIteration:
                return
        yield item
