"""Torch's intra-op thread count for a block of work, restored afterwards.

On small batched kernels (the rod solver, the MDN, the bound) one thread per process is
usually fastest on a busy machine: two threads wait on each other.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch


@contextlib.contextmanager
def torch_threads(threads: int | None, field: str = "threads") -> Iterator[None]:
    """Run the block with ``threads`` torch threads (``None``/0: leave the setting as it is).

    ``field`` names the config key in the error for a bad value.
    """
    previous = torch.get_num_threads()
    if threads:
        if int(threads) < 1:
            raise ValueError(f"{field}={threads!r}: must be a positive integer or null")
        torch.set_num_threads(int(threads))
    try:
        yield
    finally:
        torch.set_num_threads(previous)
