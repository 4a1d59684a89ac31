"""Context-dependent visemes by clustering the articulatory targets (Section 3.5).

Per phoneme, the 12-D targets (x, y, z of P1..P4 in the head frame) of its
realisations are clustered with K-means: for each number of clusters k in a
range, 40 runs from different seeds, keeping the run with the smallest
Davies-Bouldin index [28]; k is chosen by that index too. The centroid of a
cluster is the viseme's target.

The Davies-Bouldin index cannot score a single cluster, yet most vowels of the
paper have one viseme (Table 1). The rule used here (:func:`cluster_phoneme`):
a k >= 2 is *admissible* when every pair of its centroids is farther apart than
a minimum separation; k is the admissible one with the smallest index, and
k = 1 when none is. The minimum separation is a multiple
(:attr:`ClusteringSettings.separation_factor`, 3.5) of the targets' measured
noise, the pooled RMS 12-D distance of a realisation from the mean of the
realisations of the same phone in the same context (:func:`within_context_noise`):
repeated contexts differ only by that noise, so a split whose clusters are not
farther apart than a few times it is a split of noise. On the simulated full
corpus (``benchmarks/eval_visemes.py``; seed 0, the one the factor was chosen on)
the noise is 0.80 mm, the best split of a phoneme with one planted viseme separates
centroids by at most 1.7 mm (2.1 noise), and every true split by at least 4.2 mm
(5.2 noise); the factor 3.5 sits between them (about their geometric mean). The
held-out seed 1 gives 0.81 mm, at most 2.1 mm (2.5 noise) and at least 3.9 mm (4.8);
the targets measured through the whole video pipeline (seeds 0 and 1), 0.81-0.82 mm,
at most 2.1 mm and at least 3.8 mm.
Without the rule the index would split each of the five one-viseme vowels.

A target near positions that were not measured (a gap the tracker filled, an
uncertain assignment: the target's ``filled``) is doubtful: it takes no part in
choosing a phoneme's visemes, and joins the one with the nearest centroid after
(:attr:`ClusteringSettings.hold_doubtful`). On the simulated full corpus through
the video pipeline, one such target ([upi] with P3 bridged over a gap) otherwise
made a viseme of its own.

Vowels seen in few contexts (the paper's [e ɛ ɔ o]) are not clustered: the
centroid of their realisations is assigned to the nearest vocalic viseme
(:func:`assign_to_nearest`); the paper found [e]→⟨ɐ⟩, [ɛ]→⟨a⟩, [ɔ]→⟨ɐ⟩, [o]→⟨u⟩.

The visemes of a phoneme are named as the paper does (``p1``, ``p2``...; the
phoneme alone when it has one, :func:`analysis.visemes.tables.viseme_name`) and
numbered in the order of their earliest context (:func:`context_key`):
word-initial contexts first, then by left and right neighbour in the order
:data:`PHONE_ORDER`. This gives the paper's numbering (⟨l1⟩ holds [li], ⟨l2⟩
[la], ⟨l3⟩ [lu], ⟨l4⟩ [ilu]).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from analysis.errors import WorkbenchError
from analysis.visemes.tables import PAPER_PHONEME, VOWEL_ASSIGNMENT, viseme_name

__all__ = ["ClusteringSettings", "PhonemeClustering", "cluster_phoneme", "within_context_noise",
           "assign_to_nearest", "context_key", "order_clusters", "PHONE_ORDER",
           "DEFAULT_NOISE_MM", "SEPARATION_FACTOR", "cluster_realisations", "names_for", "davies_bouldin"]

PHONE_ORDER = ("i", "e", "ɛ", "a", "ɔ", "o", "u", "ɪ", "ɐ", "ʊ",
               "p", "t", "k", "f", "s", "ʃ", "l", "ʎ", "ɣ", "ɾ")
"""The order of neighbours when numbering a phoneme's visemes (the paper's corpus order);
other phones come after these, in code-point order."""

SEPARATION_FACTOR = 3.5
"""A split is kept when its centroids are more than this many times the noise apart."""

DEFAULT_NOISE_MM = 0.8
"""Noise assumed when no context is repeated (the simulated full corpus measures 0.80-0.81 mm)."""


@dataclass(frozen=True)
class ClusteringSettings:
    """How a session's targets are clustered into visemes.

    Attributes
    ----------
    k_min, k_max : int
        The range of cluster counts tried per phoneme (``k_max`` is also capped at
        n - 1 realisations, which the Davies-Bouldin index needs); ``k_min = 1`` lets a
        phoneme keep one viseme.
    runs : int
        K-means runs per k, from different seeds (the paper's 40).
    seed : int
        Seed of the runs' seeds: the same seed gives the same clustering.
    separation_factor : float
        Minimum centroid separation, in multiples of the measured noise.
    min_separation_mm : float or None
        A fixed minimum separation instead (mm); None to use the measured noise.
    default_noise_mm : float
        The noise when no context has two realisations to measure it from.
    assign : tuple of str
        Phones assigned to the nearest vocalic viseme instead of clustered.
    fixed_assignments : dict
        Phone -> viseme to use instead of the nearest (empty: always the nearest).
    phoneme_of : dict
        Phones clustered together under another name (the paper's /r/: [ɣ] and [ɾ]).
    hold_doubtful : bool
        Realisations whose target is near positions that were not measured (filled over a
        gap, or uncertain) take no part in choosing a phoneme's visemes: each then joins
        the viseme of its phoneme with the nearest centroid.
    """

    k_min: int = 1
    k_max: int = 6
    runs: int = 40
    seed: int = 0
    separation_factor: float = SEPARATION_FACTOR
    min_separation_mm: float | None = None
    default_noise_mm: float = DEFAULT_NOISE_MM
    assign: tuple[str, ...] = tuple(VOWEL_ASSIGNMENT)
    fixed_assignments: dict[str, str] = field(default_factory=dict)
    phoneme_of: dict[str, str] = field(default_factory=lambda: dict(PAPER_PHONEME))
    hold_doubtful: bool = True

    def validate(self) -> "ClusteringSettings":
        """This object, or a :class:`WorkbenchError` naming the bad setting."""
        if not 1 <= self.k_min <= self.k_max:
            raise WorkbenchError(f"the k range must be 1 <= k_min <= k_max, got "
                                 f"{self.k_min}-{self.k_max}")
        if self.runs < 1:
            raise WorkbenchError(f"runs must be at least 1, got {self.runs}")
        if self.seed < 0:
            raise WorkbenchError(f"the seed must be non-negative, got {self.seed}")
        if not self.separation_factor >= 0 or not self.default_noise_mm >= 0:
            raise WorkbenchError("the separation factor and the default noise must be >= 0")
        if self.min_separation_mm is not None and not self.min_separation_mm >= 0:
            raise WorkbenchError(f"the minimum separation must be >= 0 mm, got "
                                 f"{self.min_separation_mm}")
        return self

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["assign"] = list(self.assign)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "ClusteringSettings":
        d = dict(d)
        d["assign"] = tuple(d.get("assign", ()))
        return cls(**d)

    def phoneme(self, phone: str) -> str:
        """The name `phone` is clustered under."""
        return self.phoneme_of.get(phone, phone)


@dataclass(frozen=True)
class PhonemeClustering:
    """The clustering of one phoneme's targets.

    Attributes
    ----------
    labels : (n,) int ndarray
        Cluster of each target, 0 .. k - 1 (in the order of the input clusters
        K-means found; :func:`order_clusters` renumbers them).
    centroids : (k, 12) ndarray
    k : int
        The chosen number of clusters.
    db_index : dict[int, float]
        The smallest Davies-Bouldin index over the runs, per k >= 2 tried.
    separation_mm : dict[int, float]
        The smallest distance between two centroids of that best run, per k >= 2.
    min_separation_mm : float
        The separation a k >= 2 needed to be admissible.
    """

    labels: np.ndarray
    centroids: np.ndarray
    k: int
    db_index: dict[int, float]
    separation_mm: dict[int, float]
    min_separation_mm: float


def davies_bouldin(x: np.ndarray, labels: np.ndarray) -> float:
    """The Davies-Bouldin index of a partition [28], as scikit-learn's ``davies_bouldin_score``.

    The mean over clusters of the largest ``(s_i + s_j) / d_ij``, with ``s_i`` the mean
    distance of cluster i's points to its centroid and ``d_ij`` the distance between
    centroids (0 when two centroids coincide). The same number as scikit-learn's
    (a test holds it), without its input checks, which cost more than the sum itself
    on the few targets of a phoneme, and the index is taken for every K-means run.

    Examples
    --------
    >>> x = np.array([[0.0], [2.0], [10.0], [12.0]])
    >>> davies_bouldin(x, np.array([0, 0, 1, 1]))
    0.2
    """
    x = np.asarray(x, dtype=float)
    _, labels = np.unique(labels, return_inverse=True)
    k = int(labels.max()) + 1
    counts = np.bincount(labels, minlength=k)
    centroids = np.zeros((k, x.shape[1]))
    np.add.at(centroids, labels, x)
    centroids /= counts[:, None]
    spread = np.bincount(labels, weights=np.linalg.norm(x - centroids[labels], axis=1),
                         minlength=k) / counts
    d = np.linalg.norm(centroids[:, None, :] - centroids[None, :, :], axis=2)
    if np.allclose(spread, 0) or np.allclose(d, 0):
        return 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = (spread[:, None] + spread[None, :]) / d
    ratio[~np.isfinite(ratio)] = 0.0      # scikit-learn's convention for coinciding centroids
    np.fill_diagonal(ratio, 0.0)
    return float(ratio.max(axis=1).mean())


def _min_separation(centroids: np.ndarray) -> float:
    d = np.linalg.norm(centroids[:, None, :] - centroids[None, :, :], axis=2)
    return float(d[np.triu_indices(len(centroids), 1)].min())


def cluster_phoneme(targets: np.ndarray, *, k_range: tuple[int, int] = (1, 6), runs: int = 40,
                    seed: int = 0, min_separation_mm: float = SEPARATION_FACTOR * DEFAULT_NOISE_MM
                    ) -> PhonemeClustering:
    """Cluster one phoneme's articulatory targets (Section 3.5).

    For each k from ``max(k_range[0], 2)`` to ``min(k_range[1], n - 1, distinct targets)``,
    `runs` K-means fits (scikit-learn, one initialisation each, k-means++, seeds drawn
    from `seed`) are scored with the Davies-Bouldin index (:func:`davies_bouldin`) and
    the smallest kept. A k is
    admissible when every pair of its centroids is more than `min_separation_mm` apart;
    the chosen k is the admissible one with the smallest index, or 1 (when ``k_range``
    allows it) when none is; with ``k_range[0] >= 2`` the smallest index wins regardless.

    Parameters
    ----------
    targets : (n, d) ndarray
        One row per realisation (d = 12: x, y, z of P1..P4, mm).
    k_range : (int, int)
        Smallest and largest k, inclusive.
    runs : int
        Fits per k (the paper's 40).
    seed : int
        Same seed, same result.
    min_separation_mm : float
        The k = 1 rule's threshold (see the module's notes for how it is chosen).

    Returns
    -------
    PhonemeClustering

    Raises
    ------
    WorkbenchError
        For an empty or non-finite `targets`, or a bad `k_range`.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> blobs = np.concatenate([rng.normal(0, 0.3, (6, 12)), rng.normal(5, 0.3, (6, 12))])
    >>> cluster_phoneme(blobs, runs=5).k, cluster_phoneme(blobs[:6], runs=5).k
    (2, 1)
    """
    from sklearn.cluster import KMeans
    from threadpoolctl import threadpool_limits

    x = np.asarray(targets, dtype=float)
    if x.ndim != 2 or len(x) == 0:
        raise WorkbenchError(f"targets must be a non-empty (n, d) array, got shape {x.shape}")
    if not np.isfinite(x).all():
        raise WorkbenchError("targets hold NaN or infinite values")
    k_lo, k_hi = int(k_range[0]), int(k_range[1])
    if not 1 <= k_lo <= k_hi:
        raise WorkbenchError(f"the k range must be 1 <= k_min <= k_max, got {k_lo}-{k_hi}")
    n = len(x)
    distinct = len(np.unique(np.round(x, 9), axis=0))
    k_top = min(k_hi, n - 1, distinct)
    seeds = np.random.default_rng(seed).integers(0, 2**31 - 1, size=runs)
    db: dict[int, float] = {}
    sep: dict[int, float] = {}
    best: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    with threadpool_limits(1), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k in range(max(k_lo, 2), k_top + 1):
            seen: set[bytes] = set()
            for s in seeds:
                fit = KMeans(n_clusters=k, n_init=1, random_state=int(s)).fit(x)
                labels = fit.labels_
                _, canon = np.unique(labels, return_inverse=True)
                if canon.max() + 1 < k:
                    continue
                # the same partition from another seed scores the same
                first = {}
                key = np.array([first.setdefault(v, len(first)) for v in canon]).tobytes()
                if key in seen:
                    continue
                seen.add(key)
                score = davies_bouldin(x, labels)
                if score < db.get(k, np.inf):
                    db[k] = score
                    best[k] = (labels.astype(int), fit.cluster_centers_.copy())
            if k in best:
                sep[k] = _min_separation(best[k][1])
    candidates = [k for k in db if sep[k] > min_separation_mm] if k_lo == 1 else list(db)
    if candidates:
        k = min(candidates, key=lambda j: (db[j], j))
        labels, centroids = best[k]
    elif k_lo == 1 or not db:
        k, labels, centroids = 1, np.zeros(n, dtype=int), x.mean(axis=0, keepdims=True)
    return PhonemeClustering(labels=labels, centroids=centroids, k=k, db_index=db,
                             separation_mm=sep, min_separation_mm=float(min_separation_mm))


def within_context_noise(targets: np.ndarray, groups: Sequence[Any]) -> tuple[float, int]:
    """Pooled RMS distance of a target from the mean of its context's targets.

    Parameters
    ----------
    targets : (n, d) ndarray
    groups : sequence of n hashables
        The context of each target (e.g. ``(phoneme, left, right)``): realisations in the
        same context are taken to differ by noise only.

    Returns
    -------
    noise_mm : float
        ``sqrt(sum of squared deviations from the group means / (n - n_groups))`` over
        groups of two or more, the unbiased estimate of the RMS 12-D noise; NaN when no
        group has two members.
    dof : int
        The degrees of freedom it rests on (``n - n_groups`` over those groups).

    Examples
    --------
    >>> x = np.array([[0.0, 0.0], [2.0, 0.0], [5.0, 5.0]])
    >>> within_context_noise(x, ["a", "a", "b"])
    (1.4142135623730951, 1)
    """
    x = np.asarray(targets, dtype=float)
    keys = list(groups)
    if len(keys) != len(x):
        raise WorkbenchError(f"{len(keys)} contexts for {len(x)} targets")
    _, inv, counts = np.unique(np.array([repr(g) for g in keys]), return_inverse=True,
                               return_counts=True)
    if len(x) == 0 or counts.max(initial=0) < 2:
        return float("nan"), 0
    sums = np.zeros((len(counts), x.shape[1]))
    np.add.at(sums, inv, x)
    means = sums / counts[:, None]
    keep = counts[inv] >= 2
    ss = float(((x[keep] - means[inv[keep]]) ** 2).sum())
    dof = int((counts[counts >= 2] - 1).sum())
    return float(np.sqrt(ss / dof)), dof


def assign_to_nearest(targets: np.ndarray, centroids: np.ndarray) -> tuple[int, float]:
    """The centroid nearest the mean of `targets` (Section 3.5, the non-extreme vowels).

    Returns
    -------
    index : int
        Row of `centroids`.
    distance_mm : float

    Examples
    --------
    >>> assign_to_nearest(np.array([[1.0, 0.0], [1.2, 0.0]]), np.array([[0.0, 0.0], [3.0, 0.0]]))
    (0, 1.1)
    """
    c = np.asarray(centroids, dtype=float)
    if len(c) == 0:
        raise WorkbenchError("no viseme to assign to")
    d = np.linalg.norm(c - np.asarray(targets, dtype=float).mean(axis=0), axis=1)
    j = int(np.argmin(d))
    return j, round(float(d[j]), 12)


def _rank(phone: str | None) -> tuple[int, str]:
    if phone is None or phone == "":
        return (-1, "")
    if phone in PHONE_ORDER:
        return (PHONE_ORDER.index(phone), "")
    return (len(PHONE_ORDER), phone)


def context_key(left: str | None, right: str | None) -> tuple:
    """Sort key of a context: word-initial first, then left, then right by :data:`PHONE_ORDER`.

    Examples
    --------
    >>> sorted([("i", "ɪ"), (None, "u"), (None, "i"), ("a", "ɪ")], key=lambda c: context_key(*c))
    [(None, 'i'), (None, 'u'), ('i', 'ɪ'), ('a', 'ɪ')]
    """
    return (left is not None and left != "", _rank(left), _rank(right))


def order_clusters(labels: np.ndarray, contexts: Sequence[tuple[str | None, str | None]]
                   ) -> np.ndarray:
    """Renumber clusters 0.. in the paper's order: by their earliest context, then size.

    Parameters
    ----------
    labels : (n,) int ndarray
    contexts : sequence of n (left, right)

    Returns
    -------
    (n,) int ndarray
        The same partition, cluster 0 being the one whose earliest context
        (:func:`context_key`) comes first.
    """
    labels = np.asarray(labels, dtype=int)
    keys = [context_key(*c) for c in contexts]
    clusters = sorted(set(labels.tolist()))
    order = sorted(clusters, key=lambda c: (min(keys[i] for i in np.flatnonzero(labels == c)),
                                            -int((labels == c).sum())))
    remap = {old: new for new, old in enumerate(order)}
    return np.array([remap[v] for v in labels.tolist()], dtype=int)


def names_for(phoneme: str, count: int) -> list[str]:
    """The viseme names of a phoneme with `count` visemes, in order (:func:`viseme_name`)."""
    return [viseme_name(phoneme, i + 1, count) for i in range(count)]


def cluster_realisations(realisations: Sequence[Any], settings: ClusteringSettings | None = None,
                         *, progress=None) -> dict[str, Any]:
    """Cluster every phoneme of a set of realisations into visemes (Section 3.5).

    Parameters
    ----------
    realisations : sequence of Realisation
        (:mod:`analysis.visemes.realisations`), from one session or several.
    settings : ClusteringSettings, optional
    progress : callable, optional
        ``progress(done, total)`` per phoneme.

    Returns
    -------
    dict
        The clustering record (JSON-ready; ``store.put_clustering``)::

            {"version": 1, "inputs": digest, "settings": {...},
             "noise_mm", "noise_dof", "min_separation_mm", "n_realisations",
             "phonemes": {phoneme: {"phones", "n", "k", "db_index": {k: ..},
                                    "separation_mm": {k: ..}}},
             "visemes": [{"name", "phoneme", "members": [ids], "target": [12]}],
             "assignments": [{"phone", "viseme", "distance_mm", "members": [ids]}]}

        Visemes are listed by phoneme, then number; members in the realisations' order.
    """
    from analysis.speech.inventory import is_vowel
    from analysis.visemes.realisations import targets_digest

    s = (settings or ClusteringSettings()).validate()
    reals = list(realisations)
    ids = [r.id for r in reals]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise WorkbenchError(f"two realisations share the identity {dup!r}")
    x = np.array([r.target for r in reals], dtype=float).reshape(len(reals), -1)
    units = [s.phoneme(r.phone) for r in reals]
    noise, dof = within_context_noise(x, [(u, r.left, r.right) for u, r in zip(units, reals)])
    used_noise = noise if dof > 0 else s.default_noise_mm
    min_sep = (s.min_separation_mm if s.min_separation_mm is not None
               else s.separation_factor * used_noise)
    assigned = set(s.assign)
    groups: dict[str, list[int]] = {}
    for i, u in enumerate(units):
        groups.setdefault(u, []).append(i)
    clustered = sorted((u for u in groups if u not in assigned), key=_rank)
    phonemes: dict[str, Any] = {}
    visemes: list[dict[str, Any]] = []
    for done, u in enumerate(clustered):
        idx = groups[u]
        held = [i for i in idx if s.hold_doubtful and reals[i].doubtful]
        if len(held) == len(idx):
            held = []
        shaping = [i for i in idx if i not in held]
        fit = cluster_phoneme(x[shaping], k_range=(s.k_min, s.k_max), runs=s.runs,
                              seed=s.seed, min_separation_mm=min_sep)
        raw = np.empty(len(idx), dtype=int)
        pos = {i: j for j, i in enumerate(idx)}
        raw[[pos[i] for i in shaping]] = fit.labels
        for i in held:
            raw[pos[i]] = int(np.argmin(np.linalg.norm(fit.centroids - x[i], axis=1)))
        labels = order_clusters(raw, [(reals[i].left, reals[i].right) for i in idx])
        names = names_for(u, fit.k)
        for c, name in enumerate(names):
            members = [idx[j] for j in np.flatnonzero(labels == c)]
            visemes.append({"name": name, "phoneme": u, "members": [ids[i] for i in members],
                            "target": [round(float(v), 4) for v in x[members].mean(axis=0)]})
        phonemes[u] = {"phones": sorted({reals[i].phone for i in idx}), "n": len(idx),
                       "k": fit.k, "held": len(held),
                       "db_index": {str(k): round(v, 4) for k, v in fit.db_index.items()},
                       "separation_mm": {str(k): round(v, 4) for k, v in fit.separation_mm.items()}}
        if progress is not None:
            progress(done + 1, len(clustered))
    vocalic = [v for v in visemes if is_vowel(v["phoneme"])
               or any(is_vowel(p) for p in phonemes[v["phoneme"]]["phones"])]
    assignments = []
    for u in sorted((u for u in groups if u in assigned), key=_rank):
        idx = groups[u]
        fixed = s.fixed_assignments.get(u)
        if fixed is not None:
            target = next((v for v in visemes if v["name"] == fixed), None)
            if target is None:
                raise WorkbenchError(f"[{u}] is to be assigned to the viseme {fixed!r}, which "
                                     f"the clustering did not find")
            dist = float(np.linalg.norm(x[idx].mean(axis=0) - np.asarray(target["target"])))
        else:
            if not vocalic:
                raise WorkbenchError(f"no vocalic viseme to assign [{u}] to: the targets hold "
                                     f"no clustered vowel")
            j, dist = assign_to_nearest(x[idx], np.array([v["target"] for v in vocalic]))
            target = vocalic[j]
        assignments.append({"phone": u, "viseme": target["name"], "distance_mm": round(dist, 4),
                            "members": [ids[i] for i in idx]})
    return {"version": 1, "inputs": targets_digest(reals, s.to_dict()), "settings": s.to_dict(),
            "noise_mm": None if dof == 0 else round(noise, 4), "noise_dof": dof,
            "min_separation_mm": round(float(min_sep), 4), "n_realisations": len(reals),
            "phonemes": phonemes, "visemes": visemes, "assignments": assignments}
