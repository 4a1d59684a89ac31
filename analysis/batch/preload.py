"""Importing this module warms the process for batch work (:func:`analysis.batch.warm.warm_up`).

It is the module the local pool's forkserver preloads, so that the workers it forks start
warm, and the one to give a Dask worker: ``dask worker tcp://host:8786 --nthreads 1
--preload analysis.batch.preload``.
"""

from analysis.batch.tasks import limit_threads
from analysis.batch.warm import warm_up, worker_malloc

limit_threads()
worker_malloc()  # large fixed thresholds (a Dask nanny's MALLOC_TRIM_THRESHOLD_ undone)
warm_up()


def dask_setup(worker) -> None:  # noqa: ARG001 - Dask's preload hook; the import did the work
    """Dask's preload hook (the warm-up ran when the module was imported)."""
