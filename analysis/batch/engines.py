"""Where the tasks run: a local process pool (the default), or a Dask distributed cluster.

Both run the same tasks (:mod:`analysis.batch.tasks`): a session is one task running its
steps in order (so one writer per ``project.sqlite``), and a speaker's database is a task
that depends on that speaker's sessions. Only the summaries travel back.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Any

from analysis.batch.corpus import Corpus
from analysis.batch.tasks import SessionJob, build_speaker, limit_threads, run_session
from analysis.errors import WorkbenchError

__all__ = ["BatchResult", "run_serial", "run_pool", "run_dask"]

Event = Callable[[str, dict[str, Any], int, int], None]
"""``on_event(kind ('session' | 'speaker'), summary, done, total)``."""


@dataclass
class BatchResult:
    """The summaries of a batch: one per session and one per speaker, in corpus order."""

    sessions: list[dict[str, Any]] = field(default_factory=list)
    speakers: list[dict[str, Any]] = field(default_factory=list)

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The sessions and speakers that failed."""
        return [s for s in self.sessions + self.speakers if s["status"] != "ok"]


def _jobs(corpus: Corpus, steps: Sequence[str], settings, force: bool) -> list[SessionJob]:
    return [SessionJob(e.name, str(e.folder), e.speaker, tuple(steps), settings=settings,
                       force=force) for e in corpus.entries]


def _order(corpus: Corpus, sessions: dict[str, dict], speakers: dict[str, dict]) -> BatchResult:
    return BatchResult([sessions[e.name] for e in corpus.entries if e.name in sessions],
                       [speakers[s] for s in corpus.speakers() if s in speakers])


def _quiet(kind, summary, done, total) -> None:
    return None


def run_serial(corpus: Corpus, steps: Sequence[str], out_dir: str, *, settings=None,
               force: bool = False, on_event: Event | None = None,
               databases: bool = True) -> BatchResult:
    """Every session one after another in this process (the baseline; ``--workers 0``)."""
    on_event = on_event or _quiet
    jobs = _jobs(corpus, steps, settings, force)
    total = len(jobs) + (len(corpus.speakers()) if databases else 0)
    sessions: dict[str, dict] = {}
    speakers: dict[str, dict] = {}
    for job in jobs:
        sessions[job.name] = run_session(job)
        on_event("session", sessions[job.name], len(sessions), total)
    if databases:
        for speaker, entries in corpus.speakers().items():
            speakers[speaker] = build_speaker(speaker, [str(e.folder) for e in entries], out_dir,
                                              settings, *[sessions[e.name] for e in entries])
            on_event("speaker", speakers[speaker], len(sessions) + len(speakers), total)
    return _order(corpus, sessions, speakers)


def _context() -> multiprocessing.context.BaseContext:
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def run_pool(corpus: Corpus, steps: Sequence[str], out_dir: str, *, workers: int = 2,
             settings=None, force: bool = False, on_event: Event | None = None,
             databases: bool = True) -> BatchResult:
    """The tasks on a local :class:`~concurrent.futures.ProcessPoolExecutor`.

    Workers start by forkserver (spawn where there is none) with one OpenCV/BLAS thread
    each. A speaker's database is submitted when the last of its sessions has ended. On
    Ctrl-C the tasks not started are cancelled; the steps that ended are stored in each
    session's project, so the next run resumes.
    """
    on_event = on_event or _quiet
    jobs = _jobs(corpus, steps, settings, force)
    by_speaker = corpus.speakers()
    total = len(jobs) + (len(by_speaker) if databases else 0)
    sessions: dict[str, dict] = {}
    speakers: dict[str, dict] = {}
    pool = ProcessPoolExecutor(max_workers=max(1, workers), mp_context=_context(),
                               initializer=limit_threads)
    try:
        pending = {pool.submit(run_session, job): ("session", job) for job in jobs}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                kind, what = pending.pop(fut)
                try:
                    summary = fut.result()
                except Exception as exc:  # a worker died (killed, out of memory)
                    summary = ({"name": what.name, "speaker": what.speaker, "folder": what.folder,
                                "status": "failed", "error": f"worker lost: {exc}", "ran": [],
                                "skipped": [], "seconds": {}} if kind == "session" else
                               {"speaker": what, "status": "failed", "error": str(exc),
                                "sessions": [], "visemes": []})
                if kind == "session":
                    sessions[what.name] = summary
                    on_event("session", summary, len(sessions) + len(speakers), total)
                    entries = by_speaker[what.speaker]
                    if databases and all(e.name in sessions for e in entries):
                        f = pool.submit(build_speaker, what.speaker,
                                        [str(e.folder) for e in entries], out_dir, settings,
                                        *[sessions[e.name] for e in entries])
                        pending[f] = ("speaker", what.speaker)
                else:
                    speakers[what] = summary
                    on_event("speaker", summary, len(sessions) + len(speakers), total)
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    return _order(corpus, sessions, speakers)


def run_dask(corpus: Corpus, steps: Sequence[str], out_dir: str, *, scheduler: Any,
             settings=None, force: bool = False, on_event: Event | None = None,
             databases: bool = True) -> BatchResult:
    """The same tasks on a Dask distributed cluster.

    Parameters
    ----------
    scheduler : str or distributed.Client
        The scheduler's address (``tcp://host:8786``) or a client already connected. The
        workers must see the session folders at the same paths (a shared file system).

    Each session is one ``client.submit(run_session, ...)``; each speaker's database a
    ``client.submit(build_speaker, ..., *session_futures)``, which Dask runs when those
    futures are done and to which it hands their summaries. Dask schedules, moves the
    summaries and keeps the keys unique (``pure=False``).

    Raises
    ------
    WorkbenchError
        When dask.distributed is not installed (``pip install .[batch]``) or the scheduler
        cannot be reached.
    """
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        raise WorkbenchError("a cluster needs dask.distributed: pip install "
                             "'visemes-workbench[batch]' (or dask[distributed])") from None
    on_event = on_event or _quiet
    own = not isinstance(scheduler, Client)
    if own:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise WorkbenchError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
    else:
        client = scheduler
    every: list = []
    try:
        client.run(limit_threads)
        jobs = _jobs(corpus, steps, settings, force)
        futures = {job.name: client.submit(run_session, job, pure=False,
                                           key=f"session-{job.name}-{id(job):x}")
                   for job in jobs}
        kinds = {futures[j.name].key: ("session", j.name) for j in jobs}
        every += list(futures.values())
        if databases:
            for speaker, entries in corpus.speakers().items():
                f = client.submit(build_speaker, speaker, [str(e.folder) for e in entries],
                                  out_dir, settings, *[futures[e.name] for e in entries],
                                  pure=False)
                kinds[f.key] = ("speaker", speaker)
                every.append(f)
        sessions: dict[str, dict] = {}
        speakers: dict[str, dict] = {}
        for fut in as_completed(every):
            kind, name = kinds[fut.key]
            try:
                summary = fut.result()
            except Exception as exc:  # the task was lost (workers killed), after Dask's retries
                summary = {"status": "failed", "error": f"task lost: {exc}", "ran": [],
                           "skipped": [], "seconds": {}, "sessions": [], "visemes": [],
                           **({"name": name, "speaker": "", "folder": ""} if kind == "session"
                              else {"speaker": name})}
            (sessions if kind == "session" else speakers)[name] = summary
            on_event(kind, summary, len(sessions) + len(speakers), len(every))
        return _order(corpus, sessions, speakers)
    except BaseException:
        if every:
            client.cancel(every)
        raise
    finally:
        if own:
            client.close()
