"""Speech computations run their matrix products on one BLAS thread.

The products of alignment are small (a few hundred frames by a filter bank or a few dozen
Gaussians): waking BLAS worker threads costs far more than they save, and on a shared
machine much more (a (201, 257) x (257, 30) product took 20 ms with the threads, 0.1 ms
without, on this project's 2 shared cores).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TypeVar

__all__ = ["single_blas_thread"]

F = TypeVar("F", bound=Callable)


def single_blas_thread(fn: F) -> F:
    """Decorate `fn` to run with BLAS limited to one thread (threadpoolctl)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from threadpoolctl import threadpool_limits

        with threadpool_limits(1, user_api="blas"):
            return fn(*args, **kwargs)
    return wrapper  # type: ignore[return-value]
