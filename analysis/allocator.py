"""The C allocator (glibc) of this process: the few calls the workbench makes to it.

Elsewhere than glibc these do nothing and say so by their return value.
"""

from __future__ import annotations

import functools


@functools.cache
def _libc():
    """The C library, or None where it cannot be loaded."""
    import ctypes
    import ctypes.util

    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None


def trim() -> bool:
    """Hand the free memory the allocator keeps back to the system (``malloc_trim(0)``).

    Returns
    -------
    bool
        False where there is no ``malloc_trim``.
    """
    fn = getattr(_libc(), "malloc_trim", None)
    if fn is None:
        return False
    fn(0)
    return True


def set_thresholds(mmap_threshold: int, trim_threshold: int) -> bool:
    """Fix the allocator's mmap and trim thresholds, in bytes (``mallopt``).

    Returns
    -------
    bool
        True when both were set; False where there is no ``mallopt``.
    """
    fn = getattr(_libc(), "mallopt", None)
    if fn is None:
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3
    return bool(fn(m_mmap_threshold, mmap_threshold)) and bool(fn(m_trim_threshold, trim_threshold))
