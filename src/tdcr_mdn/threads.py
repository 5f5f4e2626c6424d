"""Compute threads for a block of work, restored afterwards: the one way every stage sets them.

On small batched kernels (the rod solver, the MDN, the bound) one thread per process is
usually fastest on a busy machine: two threads wait on each other.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from threadpoolctl import threadpool_limits


@contextlib.contextmanager
def compute_threads(threads: int | None, field: str = "threads") -> Iterator[int]:
    """Run the block with ``threads`` torch intra-op threads and as many BLAS/OpenMP threads
    for numpy and scipy (threadpoolctl); ``None``/0 leaves both as they are. Yields the
    torch thread count in effect.

    ``field`` names the config key in the error for a bad value.
    """
    if not threads:
        yield torch.get_num_threads()
        return
    if isinstance(threads, bool) or int(threads) != threads or int(threads) < 1:
        raise ValueError(f"{field}={threads!r}: must be a positive integer or null")
    previous = torch.get_num_threads()
    torch.set_num_threads(int(threads))
    try:
        with threadpool_limits(limits=int(threads)):
            yield int(threads)
    finally:
        torch.set_num_threads(previous)
