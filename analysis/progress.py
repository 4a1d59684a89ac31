"""Progress reporting and cancellation of long computations, one convention for all.

A long call takes ``progress: Progress = None``, a callable ``progress(done, total)``
called as the work advances; returning False (exactly ``False``, not any falsy value)
asks the computation to stop, which it does by raising
:class:`~analysis.errors.Cancelled` at its next report, having stored nothing.
:func:`report` is that report-and-check in one call.

Examples
--------
>>> seen = []
>>> report(lambda done, total: seen.append((done, total)), 1, 4)
>>> seen
[(1, 4)]
>>> report(None, 2, 4)                     # no callback: nothing to do
>>> report(lambda done, total: False, 3, 4)
Traceback (most recent call last):
...
analysis.errors.Cancelled: cancelled
"""

from __future__ import annotations

from typing import Callable

from analysis.errors import Cancelled

__all__ = ["Cancelled", "Progress", "report"]

#: ``progress(done, total)``; returning False cancels. None: no reporting.
Progress = Callable[[int, int], object] | None


def report(progress: Progress, done: int, total: int, *, what: str = "cancelled") -> None:
    """Report `done` of `total` to `progress`; raise if it asks to cancel.

    Parameters
    ----------
    progress : callable or None
        ``progress(done, total)``.
    done, total : int
    what : str
        Message of the :class:`~analysis.errors.Cancelled` raised.

    Raises
    ------
    Cancelled
        When `progress` returns False.
    """
    if progress is not None and progress(done, total) is False:
        raise Cancelled(what)
