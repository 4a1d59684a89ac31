"""The viseme steps on sessions: clustering, the database, its export.

- :func:`cluster_session` clusters a session's stored targets
  (:func:`~analysis.visemes.clustering.cluster_realisations`) and stores the record
  (``store.put_clustering``) with a digest of the realisations it used;
  :func:`clustering_out_of_date` compares that digest with the targets stored now.
- :func:`visemes_session` is the pipeline step ``visemes``: it clusters when there is no
  clustering or it is out of date, applies a person's edits
  (:mod:`analysis.visemes.decisions`), builds the database and stores it
  (``store.put_visemes``).
- :func:`session_database` and :func:`sessions_database` build the database of one
  session, or of several sessions of one speaker pooled (realisations keyed by session).
- :func:`export_visemes` writes ``visemes.json`` and ``visemes_table.csv``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from analysis.errors import WorkbenchError
from analysis.markers import FIDUCIALS
from analysis.progress import Progress, report

__all__ = ["session_realisations", "clustering_out_of_date", "cluster_session",
           "visemes_session", "session_database", "sessions_database", "rest_positions",
           "export_visemes", "session_ids"]


def session_realisations(store, session_id: str | None = None, *,
                         prompts: Sequence[str] | None = None) -> list[Any]:
    """The realisations of a session's stored targets, with their identities.

    `prompts` (the session's) key the words by prompt; without them, the prompts the
    stored clustering was made with, if any.

    Raises
    ------
    WorkbenchError
        When the project holds no targets (run ``visemes targets``).
    """
    from analysis.visemes.realisations import realisations_from_targets

    records = store.get_targets()
    if not records:
        raise WorkbenchError("no articulatory targets: run `visemes targets` first",
                             path=store.path)
    needed = ("word", "word_index", "phone", "start_s", "end_s", "target_s", "target")
    lacking = sorted({k for r in records for k in needed if k not in r})
    if lacking:
        raise WorkbenchError(f"the stored targets lack {', '.join(lacking)} (made by an older "
                             "version or another tool): run `visemes targets` again",
                             path=store.path)
    if prompts is None:
        prompts = (store.get_clustering() or {}).get("prompts")
    return realisations_from_targets(records, store.get_segmentation(), session=session_id,
                                     prompts=prompts)


def clustering_out_of_date(store) -> bool | None:
    """Whether the stored clustering was computed from other targets than the stored ones.

    Returns None when there is no clustering (or no targets to compare with).
    """
    from analysis.visemes.realisations import targets_digest

    clustering = store.get_clustering()
    if clustering is None or not store.get_targets():
        return None
    reals = session_realisations(store, clustering.get("session"))
    return targets_digest(reals, clustering["settings"]) != clustering["inputs"]


def cluster_session(session, store, *, settings=None, progress: Progress = None) -> dict[str, Any]:
    """Cluster a session's stored targets and store the clustering (replacing the earlier one).

    A person's edits are kept: they apply over the new clustering when it is read.

    Returns
    -------
    dict
        The clustering record.
    """
    from analysis.visemes.clustering import cluster_realisations

    reals = session_realisations(store, prompts=list(session.prompts))

    def step(done: int, total: int) -> None:
        report(progress, done, total + 1)

    step(0, 1)
    record = cluster_realisations(reals, settings, progress=step)
    record["session"] = None
    record["prompts"] = list(session.prompts)
    store.put_clustering(record)
    ks = ", ".join(f"{p} {v['k']}" for p, v in record["phonemes"].items())
    store.log("visemes", f"{len(record['visemes'])} visemes from {len(reals)} targets "
              f"(noise {record['noise_mm']} mm, split when > {record['min_separation_mm']} mm): {ks}")
    if progress is not None:
        progress(1, 1)
    return record


def rest_positions(head: np.ndarray, markers: Sequence[str], fps: float,
                   words: Sequence[Sequence[Any]], *, margin_s: float = 0.1) -> dict[str, Any]:
    """P1..P4 at rest: the median head-frame position over the frames of the pauses.

    Frames at least `margin_s` from every spoken word (the face has settled), or, when
    fewer than 5 are, every frame outside the words.

    Returns
    -------
    dict
        ``{"P1": [x, y, z], ..., "P4": [...], "source": str, "frames": int}``.

    Raises
    ------
    WorkbenchError
        When no frame outside the words has all four fiducials.
    """
    head = np.asarray(head, dtype=float)
    n = head.shape[0]
    t = np.arange(n) / fps
    spans = [(float(w[0]), float(w[1])) for w in words if str(w[2]).strip()]
    cols = [list(markers).index(m) for m in FIDUCIALS]
    pts = head[:, cols, :]
    ok = np.isfinite(pts).all(axis=(1, 2))
    for margin in (margin_s, 0.0):
        quiet = ok.copy()
        for s, e in spans:
            quiet &= ~((t > s - margin) & (t < e + margin))
        if quiet.sum() >= 5 or margin == 0.0:
            break
    if not quiet.any():
        raise WorkbenchError("no frame outside the words with P1..P4 to measure the rest "
                             "position from")
    med = np.median(pts[quiet], axis=0)
    out: dict[str, Any] = {m: [round(float(v), 4) for v in med[i]] for i, m in enumerate(FIDUCIALS)}
    out["source"] = (f"median over the pause frames at least {margin:g} s from speech"
                     if margin else "median over the frames outside the words")
    out["frames"] = int(quiet.sum())
    return out


def _rest_of(session, store) -> dict[str, Any]:
    got = store.get_arrays("trajectories")
    seg = store.get_segmentation() or {}
    if got is None or "head" not in got[0]:
        raise WorkbenchError("no 3D trajectories to measure the rest position from: run "
                             "`visemes reconstruct`", path=session.project_path)
    arrays, meta = got
    rest = rest_positions(arrays["head"], meta.get("markers", session.markers),
                          float(meta.get("fps", session.fps)), seg.get("words", []))
    return rest


def _tmj(session, store) -> dict[str, Any] | None:
    try:
        from analysis.visemes.tmj_centre import tmj_centre_for
    except ImportError:
        return None
    try:
        return tmj_centre_for(session, store).to_dict()
    except WorkbenchError:
        return None


def _session_entry(session, store, session_id, reals) -> dict[str, Any]:
    from analysis.visemes.realisations import targets_digest

    seg = store.get_segmentation() or {}
    return {"id": session_id, "folder": session.folder.name, "fps": float(session.fps),
            "words": sum(1 for w in seg.get("words", []) if str(w[2]).strip()),
            "realisations": len(reals), "targets_digest": targets_digest(reals)}


def _language(session) -> str | None:
    return session.extra.get("language") or session.extra.get("voice")


def session_database(session, store, *, speaker: str | None = None) -> dict[str, Any]:
    """The database of one session: its clustering with a person's edits applied.

    Raises
    ------
    WorkbenchError
        When there is no clustering, or it is out of date (run ``visemes cluster``).
    """
    from analysis.visemes.database import build_database
    from analysis.visemes.decisions import current_visemes

    visemes = current_visemes(store)
    clustering = store.get_clustering()
    reals = session_realisations(store, prompts=clustering.get("prompts"))
    return build_database(
        clustering, visemes, reals, sessions=[_session_entry(session, store, None, reals)],
        speaker=speaker if speaker is not None else session.extra.get("speaker"),
        corpus={"prompts": list(session.prompts), "language": _language(session)},
        rest=_rest_of(session, store), tmj_centre=_tmj(session, store))


def visemes_session(session, store, *, settings=None, progress: Progress = None,
                    recluster: bool = False) -> dict[str, Any]:
    """The pipeline step ``visemes``: cluster if needed, apply edits, store the database.

    Clusters when there is no clustering, it is out of date, `settings` differ from the
    stored ones, or `recluster`; otherwise keeps the stored one. Without `settings`, those
    the stored clustering was made with (a person's ``visemes cluster`` options), else the
    defaults.

    Returns
    -------
    dict
        The database (also ``store.get_visemes()``).
    """
    from analysis.visemes.clustering import ClusteringSettings

    stored = store.get_clustering()
    if stored is not None and stored.get("prompts") != list(session.prompts):
        recluster = True                 # the prompts the words are keyed by changed
    if settings is None and stored is not None:
        settings = ClusteringSettings.from_dict(stored["settings"])
    wanted = (settings or ClusteringSettings()).validate()
    if (recluster or stored is None or clustering_out_of_date(store)
            or stored.get("settings") != wanted.to_dict()):
        cluster_session(session, store, settings=wanted, progress=progress)
    db = session_database(session, store)
    store.put_visemes(db)
    return db


def session_ids(folders: Sequence[Path]) -> list[str]:
    """Short, distinct ids of several session folders: their names, with parents when needed.

    Examples
    --------
    >>> session_ids([Path("/a/day1"), Path("/a/day2")])
    ['day1', 'day2']
    >>> session_ids([Path("/x/one/sim"), Path("/x/two/sim")])
    ['one/sim', 'two/sim']
    """
    folders = [Path(f).resolve() for f in folders]
    if len(set(folders)) != len(folders):
        raise WorkbenchError("the same session is named twice")
    depth = 1
    while True:
        ids = ["/".join(f.parts[-depth:]) for f in folders]
        if len(set(ids)) == len(ids) or depth >= max(len(f.parts) for f in folders):
            return ids
        depth += 1


def sessions_database(sessions: Sequence[Any], *, speaker: str | None = None, settings=None,
                      progress: Progress = None) -> dict[str, Any]:
    """One database from several sessions of one speaker (the same helmet, so one head frame).

    The realisations of every session (identities prefixed by the session's id,
    :func:`session_ids`) are clustered together. A person's exclusions in each session
    apply; the other decisions (moves, merges, splits, renames) name that session's own
    visemes and are listed as skipped, with the reason. The rest position is the median
    over every session's pause frames; the TMJ centre is the first session's that has one
    marked or entered, else the first estimate.

    Parameters
    ----------
    sessions : sequence of Session
    speaker : str, optional
        Default: the sessions' ``speaker`` when they all agree.
    settings : ClusteringSettings, optional
    progress : callable, optional

    Raises
    ------
    WorkbenchError
        When a session has no targets or no trajectories, or two have different frame rates
        and prompts cannot be told apart (never: sessions may differ in both).
    """
    from analysis.session.store import open_store
    from analysis.visemes.clustering import cluster_realisations
    from analysis.visemes.database import build_database
    from analysis.visemes.decisions import apply_edits

    if not sessions:
        raise WorkbenchError("name at least one session")
    ids = session_ids([s.folder for s in sessions]) if len(sessions) > 1 else [None]
    reals: list[Any] = []
    entries, edits, edit_sessions, tmjs, prompts, speakers, languages = [], [], [], [], [], [], []
    pause_pts = []
    for session, sid in zip(sessions, ids):
        with open_store(session, readonly=True) as store:
            mine = session_realisations(store, sid, prompts=list(session.prompts))
            reals += mine
            entries.append(_session_entry(session, store, sid, mine))
            for e in store.viseme_edits():
                if e.get("op") == "exclude":
                    e = {**e, "realisation": (f"{sid}/{e['realisation']}" if sid else
                                              e["realisation"])}
                edits.append(e)
                edit_sessions.append(sid)
            rest = _rest_of(session, store)
            pause_pts.append((np.array([rest[m] for m in FIDUCIALS]), rest["frames"]))
            t = _tmj(session, store)
            if t is not None:
                tmjs.append({**t, "session": sid})
        prompts += [p for p in session.prompts if p not in prompts]
        speakers.append(session.extra.get("speaker"))
        languages.append(_language(session))
    clustering = cluster_realisations(reals, settings, progress=progress)
    visemes = apply_edits(clustering, [e for e in edits if e.get("op") == "exclude"], reals)
    skipped_sessions = [s for e, s in zip(edits, edit_sessions) if e.get("op") == "exclude"
                        and any(e is k for k, _ in visemes.skipped)]
    for e, s in zip(edits, edit_sessions):
        if e.get("op") != "exclude":
            visemes.skipped.append((e, "a decision about one session's visemes does not apply "
                                       "to several sessions pooled"))
            skipped_sessions.append(s)
    weights = np.array([n for _, n in pause_pts], dtype=float)
    rest_pts = np.average(np.stack([p for p, _ in pause_pts]), axis=0, weights=weights)
    rest = {m: [round(float(v), 4) for v in rest_pts[i]] for i, m in enumerate(FIDUCIALS)}
    rest["source"] = "each session's median over its pause frames, averaged by frame count"
    rest["frames"] = int(weights.sum())
    tmj = next((t for t in tmjs if t["source"] != "estimated"), tmjs[0] if tmjs else None)
    if speaker is None and len(set(speakers)) == 1:
        speaker = speakers[0]
    return build_database(
        clustering, visemes, reals, sessions=entries, speaker=speaker,
        corpus={"prompts": prompts,
                "language": languages[0] if len(set(languages)) == 1 else None},
        rest=rest, tmj_centre=tmj, skipped_session=skipped_sessions)


def export_visemes(session, store, out_dir: str | Path) -> list[Path]:
    """Write ``visemes.json`` and ``visemes_table.csv`` into `out_dir` when there is a clustering.

    Raises
    ------
    WorkbenchError
        When the clustering is out of date (the targets changed since): run
        ``visemes cluster``; never a database of old visemes over new targets.
    """
    from analysis.visemes.database import write_database, write_table_csv

    if store.get_clustering() is None:
        return []
    db = session_database(session, store)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [write_database(out / "visemes.json", db), write_table_csv(out / "visemes_table.csv", db)]
