"""Synthesis models: Hermite (Eq. 1), TMJ (Eqs. 2-4) and lips (Eqs. 5-7) against the simulator's
planted jaw and lips, viseme choice and its fallbacks, trajectories through their targets."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.animation.choice import Articulations, choose_viseme, choose_visemes
from analysis.animation.coarticulation import (cm_segments, cm_trajectory, fit_cohen_massaro,
                                               knot_events, paper_trajectory)
from analysis.animation.hermite import check_knots, hermite, hermite_derivative
from analysis.animation.lips import lower_lip_from_own, lower_lip_own, upper_lip
from analysis.animation.synthesis import synthesize
from analysis.animation.timeline import TimedPhone, Timeline, from_segmentation
from analysis.animation.tmj import chin_from_tmj, tmj_from_chin
from analysis.animation.visemedb import Viseme, VisemeSet, from_realisations

WORDS = ["papa", "pupo", "tite", "tata", "lulo", "lhalhe", "sassa", "fufo"]


@pytest.fixture(scope="module")
def plan():
    from analysis.simulate import plan_session

    return plan_session(corpus=WORDS, seed=4)


# ---- Hermite ---------------------------------------------------------------------------------

KNOT_T = np.array([0.0, 0.13, 0.2, 0.55, 0.6])
KNOT_V = np.array([[0.0, 1.0], [3.0, -2.0], [1.0, 5.0], [-4.0, 0.5], [2.0, 2.0]])


def test_hermite_passes_through_targets_with_zero_derivative():
    assert np.allclose(hermite(KNOT_T, KNOT_V, KNOT_T), KNOT_V, atol=1e-12)
    assert np.allclose(hermite_derivative(KNOT_T, KNOT_V, KNOT_T), 0.0, atol=1e-12)
    for h in (1e-7, -1e-7):   # the curve's own difference quotients vanish at the knots, both sides
        slope = (hermite(KNOT_T, KNOT_V, KNOT_T + h) - KNOT_V) / h
        assert np.abs(slope).max() < 1e-3


def test_hermite_between_knots_is_eq1_and_never_overshoots():
    t = np.linspace(-0.1, 0.7, 801)
    v = hermite(KNOT_T, KNOT_V, t)
    j = np.clip(np.searchsorted(KNOT_T, t, side="right") - 1, 0, len(KNOT_T) - 2)
    lo = np.minimum(KNOT_V[j], KNOT_V[j + 1]) - 1e-12
    hi = np.maximum(KNOT_V[j], KNOT_V[j + 1]) + 1e-12
    assert np.all((v >= lo) & (v <= hi))
    mid = 0.5 * (KNOT_T[:-1] + KNOT_T[1:])       # s = 1/2: the mean of I and F
    assert np.allclose(hermite(KNOT_T, KNOT_V, mid), 0.5 * (KNOT_V[:-1] + KNOT_V[1:]))
    s = 0.25                                      # Eq. (1) at s = 1/4: I (2s^3-3s^2+1) + F (3s^2-2s^3)
    t1 = KNOT_T[1] + s * (KNOT_T[2] - KNOT_T[1])
    expect = KNOT_V[1] * (2 * s**3 - 3 * s**2 + 1) + KNOT_V[2] * (3 * s**2 - 2 * s**3)
    assert np.allclose(hermite(KNOT_T, KNOT_V, np.array([t1]))[0], expect)
    assert np.allclose(v[t < 0], KNOT_V[0]) and np.allclose(v[t > 0.6], KNOT_V[-1])
    d = hermite_derivative(KNOT_T, KNOT_V, t)
    num = np.gradient(v, t, axis=0)
    inner = (t > 0.01) & (t < 0.59) & np.all(np.abs(t[:, None] - KNOT_T) > 0.003, axis=1)
    assert np.allclose(d[inner], num[inner], rtol=1e-2, atol=0.5)


def test_hermite_knots_checked():
    with pytest.raises(ValueError, match="increase"):
        check_knots([0.0, 0.2, 0.2])
    with pytest.raises(ValueError, match="two knots"):
        check_knots([0.0])


def test_simulator_uses_the_one_hermite():
    from analysis.simulate import articulation

    assert articulation.hermite is hermite


# ---- TMJ and lips against the simulator's planted jaw ------------------------------------

def test_tmj_recovers_the_planted_jaw_rotation_and_translation(plan):
    art, face = plan.art, plan.face
    markers = art.markers
    tmj = tmj_from_chin(markers[:, 3], face.tmj_centre, face.rest[3])
    assert np.allclose(tmj.theta, art.jaw_angle, atol=1e-10)
    assert np.allclose(tmj.translation, art.tmj_translation, atol=1e-9)
    assert tmj.r4 == pytest.approx(face.r4)
    assert tmj.theta_rest == pytest.approx(art.jaw_angle_rest)
    assert np.ptp(tmj.rotation_angle) > 0.05              # the jaw did move
    assert np.allclose(chin_from_tmj(tmj.theta, tmj.translation, face.tmj_centre, tmj.r4),
                       markers[:, 3, 1:], atol=1e-9)
    # the chin moves rigidly with the jaw: TMJMotion.apply of its rest position is P4
    assert np.allclose(tmj.apply(face.rest[3:4])[:, 0], markers[:, 3], atol=1e-9)


def test_lower_lip_decoupled_from_the_jaw_is_the_planted_own_motion(plan):
    art, face = plan.art, plan.face
    tmj = tmj_from_chin(art.markers[:, 3], face.tmj_centre, face.rest[3])
    own = lower_lip_own(art.markers[:, 2], tmj, face.rest[2])
    assert np.allclose(own, art.lower_lip_own, atol=1e-9)
    assert np.abs(own).max() > 1.0                         # protrusion was planted
    assert np.allclose(lower_lip_from_own(own, tmj, face.rest[2]), art.markers[:, 2], atol=1e-9)
    up = upper_lip(art.markers[:, 0], face.rest[0])
    assert np.allclose(up, np.stack([0 * art.params[:, 4], art.params[:, 4], art.params[:, 2]], 1))


def test_animation_tmj_from_synthesized_trajectories(plan):
    truth = plan.truth()
    db = _truth_db(truth)
    anim = synthesize(from_segmentation(truth["segmentation"]), db, fps=50.0)
    tmj = anim.tmj
    again = chin_from_tmj(tmj.theta, tmj.translation, db.tmj_centre, tmj.r4)
    assert np.allclose(again, anim.positions[:, 3, 1:], atol=1e-9)
    assert np.allclose(lower_lip_from_own(anim.lower_lip, tmj, db.rest[2]), anim.positions[:, 2])


# ---- viseme choice -------------------------------------------------------------------------

def _v(name, phoneme, contexts, members, value, timing=0.3):
    return Viseme(name, phoneme, np.full(12, float(value)), timing, tuple(contexts), members)


@pytest.fixture()
def small_db():
    vs = [_v("p1", "p", [(None, "a"), ("a", "ɐ"), ("ɐ", "ɐ")], 9, 1.0, -0.4),
          _v("p2", "p", [(None, "u"), ("u", "ʊ")], 3, 2.0, -0.4),
          _v("a", "a", [("p", "p"), (None, "p")], 6, 9.0),
          _v("ɐ", "ɐ", [("p", None)], 3, 4.0),
          _v("u", "u", [("p", "p")], 3, 3.0),
          _v("ʊ", "ʊ", [("p", None)], 3, 2.5)]
    return VisemeSet({v.name: v for v in vs}, rest=np.zeros((4, 3)), tmj_centre=np.array([0, -4.0, 10]))


def test_exact_nearest_and_largest(small_db):
    c = choose_viseme("p", "a", "ɐ", small_db)
    assert (c.viseme.name, c.how) == ("p1", "exact")
    c = choose_viseme("p", "u", "u", small_db)        # p2's (u, ʊ): 0.5 x 0 + |u - ʊ|
    assert (c.viseme.name, c.how) == ("p2", "nearest")
    c = choose_viseme("p", "ɔ", None, small_db)       # [ɔ] stands in as ⟨u⟩ (the paper's o -> u)
    assert (c.viseme.name, c.how) == ("p2", "nearest")
    c = choose_viseme("p", "a", "a", small_db)        # every context more than 12 mm away
    assert (c.viseme.name, c.how) == ("p1", "largest")
    art = Articulations(small_db)
    assert art.distance("b", "p") == 0.0 and art.distance("ũ", "u") == 0.0   # one group
    assert art.distance(None, "a") == pytest.approx(9.0 * np.sqrt(12))        # edge: rest
    assert np.allclose(art("p"), (9 * 1.0 + 3 * 2.0) / 12)                    # members-weighted
    assert art.distance("ʕ", "a") == 0.0                                      # unknown: no say


def test_phones_outside_the_database_are_substituted_and_listed(small_db):
    phones = [TimedPhone("", 0.0, 0.3), TimedPhone("b", 0.3, 0.4, 0), TimedPhone("ã", 0.4, 0.55, 0),
              TimedPhone("ʕ", 0.55, 0.6, 0), TimedPhone("m", 0.6, 0.7, 0),
              TimedPhone("ɐ", 0.7, 0.85, 0), TimedPhone("", 0.85, 1.2)]
    chosen, subs = choose_visemes(Timeline(phones, ["bãʕmɐ"], 1.2), small_db)
    by = {s.phone: s for s in subs}
    assert set(by) == {"b", "ã", "ʕ", "m"}
    assert (by["b"].used, by["b"].viseme) == ("p", "p1") and "p b m" in by["b"].reason
    assert by["ã"].used == "a" and "a ã" in by["ã"].reason
    assert by["ʕ"].viseme == "" and "no viseme" in by["ʕ"].reason
    assert [p.how for p in chosen] == ["rest", "nearest", "nearest", "none", "nearest", "nearest", "rest"]
    assert chosen[1].target_s == pytest.approx(0.3 - 0.4 * 0.1)       # start + timing x duration
    # the phone without a viseme gets no target: the trajectory joins its neighbours
    events = knot_events(chosen)
    assert [e[2] for e in events] == ["rest", "p1", "a", "p1", "ɐ", "rest"]


def test_vowel_without_its_group_takes_the_papers_assignment():
    vs = [_v("ɐ", "ɐ", [("p", None)], 3, 4.0), _v("p1", "p", [(None, "a")], 3, 1.0)]
    db = VisemeSet({v.name: v for v in vs}, rest=np.zeros((4, 3)), tmj_centre=np.zeros(3))
    c = choose_viseme("ẽ", "p", None, db)          # [ẽ] -> group e ẽ (absent) -> [e] -> ⟨ɐ⟩
    assert c.viseme.name == "ɐ" and "assigned" in c.reason


# ---- trajectories --------------------------------------------------------------------------

def _truth_db(truth, exclude_word=None):
    reals = [r for r in truth["realisations"] if r["word_index"] != exclude_word]
    rest = np.array([truth["face_rest"][m] for m in ("P1", "P2", "P3", "P4")])
    return from_realisations(reals, rest=rest, tmj_centre=truth["tmj"]["centre_rest"])


def test_paper_trajectory_reaches_each_target_at_its_instant_and_rests(plan):
    truth = plan.truth()
    db = _truth_db(truth)
    line = from_segmentation(truth["segmentation"])
    chosen, subs = choose_visemes(line, db)
    assert not subs and all(p.how in ("exact", "rest") for p in chosen)
    speech = [p for p in chosen if not p.is_pause]
    t = np.array([p.target_s for p in speech])
    got = paper_trajectory(chosen, db, t).reshape(-1, 12)
    assert np.allclose(got, [db.visemes[p.viseme].target for p in speech], atol=1e-9)
    rest_at = np.array([0.0, line.duration])
    assert np.allclose(paper_trajectory(chosen, db, rest_at), db.rest[None], atol=1e-9)
    # any frame rate: the curve is the same, sampled differently
    a50 = synthesize(line, db, fps=50.0)
    a120 = synthesize(line, db, fps=120.0)
    assert np.allclose(a120.positions[::12], a50.positions[::5][:len(a120.positions[::12])])
    # against the simulator's own trajectories (its rest knots are 0.18-0.3 s from the words)
    n = min(a50.n_frames, plan.art.markers.shape[0])
    rmse = np.sqrt(np.mean((a50.positions[:n] - plan.art.markers[:n, :4]) ** 2))
    assert rmse < 0.6


def test_cohen_massaro_fits_trajectories_and_runs(plan):
    truth = plan.truth()
    db = _truth_db(truth)
    line = from_segmentation(truth["segmentation"])
    chosen, _ = choose_visemes(line, db)
    seg = cm_segments(chosen, db)
    n = plan.art.markers.shape[0]
    times = np.arange(n) / truth["fps"]
    y = plan.art.markers[:, :4].reshape(n, 12)
    flat = np.sqrt(np.mean((y - y.mean(0)) ** 2))
    model = fit_cohen_massaro([(seg, times, y)], db, max_nfev=4)
    assert model.rms_mm < 0.5 * flat
    out = cm_trajectory(model, seg, times).reshape(n, 12)
    assert np.sqrt(np.mean((out - y) ** 2)) == pytest.approx(model.rms_mm, rel=1e-6)
    anim = synthesize(line, db, model="cohen-massaro", cohen_massaro=model)
    assert anim.model == "cohen-massaro" and anim.positions.shape == (anim.n_frames, 4, 3)
