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


def limit_arenas(n: int = 1) -> bool:
    """Let the allocator keep at most `n` arenas (``mallopt(M_ARENA_MAX, n)``).

    glibc gives each thread that allocates its own arena, whose freed memory it seldom
    hands back: tracking's decoding and detection threads left such memory growing with
    the recording's length (about 0.3 KB a frame), which one arena does not.
    Arenas made before the call stay; threads started after it share them.

    Returns
    -------
    bool
        False where there is no ``mallopt``.
    """
    fn = getattr(_libc(), "mallopt", None)
    if fn is None:
        return False
    m_arena_max = -8
    return bool(fn(m_arena_max, int(n)))
