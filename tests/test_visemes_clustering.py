"""Clustering of articulatory targets into visemes (Section 3.5) against known partitions."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score, davies_bouldin_score

from analysis.errors import WorkbenchError
from analysis.visemes.clustering import (ClusteringSettings, assign_to_nearest, cluster_phoneme,
                                         cluster_realisations, context_key, davies_bouldin,
                                         order_clusters, within_context_noise)
from analysis.visemes.realisations import Realisation, realisations_from_targets


def blobs(centres, n, sigma, seed=0):
    rng = np.random.default_rng(seed)
    centres = np.asarray(centres, dtype=float)
    x = np.concatenate([c + rng.normal(0, sigma, (n, centres.shape[1])) for c in centres])
    return x, np.repeat(np.arange(len(centres)), n)


def test_three_separated_blobs_are_found_exactly():
    rng = np.random.default_rng(3)
    centres = rng.normal(0, 1, (3, 12))
    centres *= 6.0 / np.linalg.norm(centres[0] - centres[1])   # a few mm apart
    x, truth = blobs(centres + [[0] * 12, [0] * 12, [8] + [0] * 11], 6, 0.2)
    fit = cluster_phoneme(x, k_range=(1, 6), runs=10, seed=0)
    assert fit.k == 3
    assert adjusted_rand_score(truth, fit.labels) == 1.0
    for c in range(3):
        np.testing.assert_allclose(fit.centroids[c], x[fit.labels == c].mean(axis=0), atol=1e-9)
    assert set(fit.db_index) == {2, 3, 4, 5, 6}
    assert fit.db_index[3] == min(fit.db_index.values())


def test_one_blob_keeps_one_viseme_and_the_rule_decides_it():
    x, _ = blobs([[0.0] * 12], 20, 0.25)
    fit = cluster_phoneme(x, runs=10, seed=0, min_separation_mm=2.0)
    assert fit.k == 1 and (fit.labels == 0).all()
    np.testing.assert_allclose(fit.centroids[0], x.mean(axis=0))
    assert max(fit.separation_mm.values()) < 2.0          # every split was tried and refused
    # without the k = 1 option the index still splits noise
    assert cluster_phoneme(x, k_range=(2, 6), runs=10, seed=0).k >= 2
    # a threshold of zero admits any split
    assert cluster_phoneme(x, runs=10, seed=0, min_separation_mm=0.0).k >= 2


def test_a_split_closer_than_the_separation_is_refused_even_when_the_index_likes_it():
    x, truth = blobs([[0.0] * 12, [1.5] + [0.0] * 11], 8, 0.05)
    assert cluster_phoneme(x, runs=10, min_separation_mm=1.0).k == 2
    assert cluster_phoneme(x, runs=10, min_separation_mm=2.0).k == 1


def test_same_seed_same_result_and_few_targets():
    x, _ = blobs([[0.0] * 12, [3.0] * 12, [0.0] * 6 + [3.0] * 6], 4, 0.8, seed=5)
    a = cluster_phoneme(x, runs=8, seed=7, min_separation_mm=0.5)
    b = cluster_phoneme(x, runs=8, seed=7, min_separation_mm=0.5)
    assert a.k == b.k and (a.labels == b.labels).all() and a.db_index == b.db_index
    two = cluster_phoneme(x[:2], runs=4)                   # n - 1 = 1: nothing to split
    assert two.k == 1 and two.db_index == {}
    same = cluster_phoneme(np.zeros((5, 12)), runs=4)       # identical targets
    assert same.k == 1


def test_bad_targets_are_refused():
    with pytest.raises(WorkbenchError, match="non-empty"):
        cluster_phoneme(np.zeros((0, 12)))
    with pytest.raises(WorkbenchError, match="NaN"):
        cluster_phoneme(np.full((4, 12), np.nan))
    with pytest.raises(WorkbenchError, match="k range"):
        cluster_phoneme(np.zeros((4, 12)), k_range=(3, 2))


def test_davies_bouldin_is_scikit_learns():
    rng = np.random.default_rng(1)
    for _ in range(50):
        x = rng.normal(size=(15, 12))
        labels = rng.integers(0, rng.integers(2, 6), 15)
        if len(set(labels.tolist())) < 2:
            continue
        assert davies_bouldin(x, labels) == pytest.approx(davies_bouldin_score(x, labels),
                                                          rel=1e-6)


def test_within_context_noise_is_the_pooled_deviation():
    rng = np.random.default_rng(2)
    means = rng.normal(0, 10, (30, 12))
    groups = np.repeat(np.arange(30), 4)
    x = means[groups] + rng.normal(0, 0.5, (120, 12))
    noise, dof = within_context_noise(x, groups.tolist())
    assert dof == 90
    assert noise == pytest.approx(0.5 * np.sqrt(12), rel=0.1)
    assert np.isnan(within_context_noise(x[:3], [0, 1, 2])[0])


def test_nearest_assignment_and_context_order():
    assert assign_to_nearest(np.array([[4.0, 0], [5.0, 0]]), np.array([[0, 0], [5, 0.0]]))[0] == 1
    assert context_key(None, "u") < context_key("i", "ɪ") < context_key("a", "ɪ")
    labels = order_clusters(np.array([0, 0, 1, 1]), [("i", "ɪ"), ("a", "ɪ"), (None, "a"), ("u", "ɐ")])
    assert labels.tolist() == [1, 1, 0, 0]


def _reals(x, phones, contexts):
    return [Realisation(id=f"{i}.0", session=None, word_index=i, phone_index=0, word="w",
                        phone=p, left=l, right=r, start_s=i, end_s=i + 0.1, target_s=i + 0.03,
                        target=x[i]) for i, (p, (l, r)) in enumerate(zip(phones, contexts))]


def test_phonemes_are_clustered_named_and_vowels_assigned():
    rng = np.random.default_rng(4)
    centre = {"p1": np.zeros(12), "p2": np.r_[6.0, np.zeros(11)],
              "a": np.r_[0, 10.0, np.zeros(10)], "u": np.r_[0, 0, 10.0, np.zeros(9)]}
    rows = ([("p", "p2", ("u", "ɪ"))] * 4 + [("p", "p1", (None, "i"))] * 4
            + [("a", "a", ("p", "p"))] * 5 + [("u", "u", ("p", "p"))] * 5
            + [("o", "u", (None, "ɪ"))] * 3)
    x = np.array([centre[v] + rng.normal(0, 0.2, 12) for _, v, _ in rows])
    x[-3:] += 1.0                                          # [o] near ⟨u⟩, not on it
    rec = cluster_realisations(_reals(x, [r[0] for r in rows], [r[2] for r in rows]),
                               ClusteringSettings(runs=5))
    names = {v["name"]: v["members"] for v in rec["visemes"]}
    assert set(names) == {"p1", "p2", "a", "u"}
    assert names["p1"] == [f"{i}.0" for i in range(4, 8)]   # [pi] numbered first
    assert names["p2"] == [f"{i}.0" for i in range(4)]
    assert rec["phonemes"]["a"]["k"] == 1 and rec["phonemes"]["p"]["k"] == 2
    (assigned,) = rec["assignments"]
    assert assigned["phone"] == "o" and assigned["viseme"] == "u"
    assert assigned["members"] == ["18.0", "19.0", "20.0"]
    again = cluster_realisations(_reals(x, [r[0] for r in rows], [r[2] for r in rows]),
                                 ClusteringSettings(runs=5))
    assert again == rec
    forced = cluster_realisations(_reals(x, [r[0] for r in rows], [r[2] for r in rows]),
                                  ClusteringSettings(runs=5, fixed_assignments={"o": "a"}))
    assert forced["assignments"][0]["viseme"] == "a"


def test_realisations_keep_their_place_when_a_phone_has_no_target():
    seg = {"words": [[0.0, 0.4, "papa"], [0.4, 0.5, ""], [0.5, 0.9, "tata"]],
           "phones": [[0.0, 0.1, "p"], [0.1, 0.2, "a"], [0.2, 0.3, "p"], [0.3, 0.4, "ɐ"],
                      [0.4, 0.5, ""], [0.5, 0.6, "t"], [0.6, 0.7, "a"], [0.7, 0.8, "t"],
                      [0.8, 0.9, "ɐ"]]}
    def rec(w, word, s, phone):
        return {"word": word, "word_index": w, "phone": phone, "left": None, "right": None,
                "start_s": s, "end_s": s + 0.1, "target_s": s + 0.02, "target": [0.0] * 12}
    records = [rec(0, "papa", 0.0, "p"), rec(0, "papa", 0.2, "p"), rec(1, "tata", 0.7, "t")]
    ids = [r.id for r in realisations_from_targets(records, seg)]
    assert ids == ["0.0", "0.2", "1.2"]
    assert [r.id for r in realisations_from_targets(records)] == ["0.0", "0.1", "1.0"]
    assert realisations_from_targets(records, seg, session="s")[2].id == "s/1.2"


def test_a_doubtful_target_joins_the_nearest_viseme_and_makes_none():
    rng = np.random.default_rng(6)
    x = np.concatenate([rng.normal(0, 0.2, (6, 12)), rng.normal(6, 0.2, (6, 12)),
                        np.full((1, 12), 12.0)])              # a far-off bridged target
    contexts = [(None, "i")] * 6 + [("u", "ɪ")] * 6 + [("a", "ɪ")]
    reals = _reals(x, ["p"] * 13, contexts)
    reals[-1] = Realisation(**{**reals[-1].__dict__, "doubtful": ("P3",)})
    held = cluster_realisations(reals, ClusteringSettings(runs=5))
    assert held["phonemes"]["p"]["k"] == 2 and held["phonemes"]["p"]["held"] == 1
    p2 = next(v for v in held["visemes"] if v["name"] == "p2")
    assert "12.0" in p2["members"]
    free = cluster_realisations(reals, ClusteringSettings(runs=5, hold_doubtful=False))
    assert free["phonemes"]["p"]["k"] == 3


def test_identities_follow_the_prompts_when_a_word_is_lost():
    from analysis.visemes.realisations import prompt_places

    seg = {"words": [[0.0, 0.4, "tata"], [0.4, 0.8, "lulo"]],
           "phones": [[0.0, 0.2, "t"], [0.2, 0.4, "a"], [0.4, 0.6, "l"], [0.6, 0.8, "u"]]}
    records = [{"word": w, "word_index": k, "phone": p, "left": None, "right": None,
                "start_s": s, "end_s": s + 0.2, "target_s": s + 0.05, "target": [0.0] * 12}
               for k, w, p, s in [(0, "tata", "t", 0.0), (1, "lulo", "l", 0.4),
                                  (1, "lulo", "u", 0.6)]]
    prompts = ["papa", "tata", "lulo"]                       # the segmentation lost "papa"
    reals = realisations_from_targets(records, seg, prompts=prompts)
    assert [r.id for r in reals] == ["1.0", "2.0", "2.1"]
    assert [r.word_index for r in reals] == [1, 2, 2]
    other = realisations_from_targets(records, seg, prompts=["tata", "fufo"])
    assert [r.id for r in other] == ["0.0", "x1.0", "x1.1"]  # a word matched to no prompt
    assert prompt_places(["a", "b", "b", "c"], ["a", "b", "c"]) == {0: 0, 1: 1, 3: 2}
