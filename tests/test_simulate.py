"""The session simulator: truth held against the videos, the audio and itself."""

from __future__ import annotations

import json

import av
import cv2
import numpy as np
import pytest
import soundfile as sf
from scipy import ndimage

from analysis.cli import main
from analysis.errors import Cancelled, WorkbenchError
from analysis.session.labels import load_labels
from analysis.session.manifest import load_session
from analysis.simulate import SimulationOptions, read_truth, simulate_session
from analysis.simulate.corpus import corpus_words, select_words

WORDS = "papa,tite"


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """One small simulated session (two words), shared by the tests of this module."""
    out = tmp_path_factory.mktemp("sim") / "session"
    simulate_session(out, corpus=WORDS, seed=3)
    return out


@pytest.fixture(scope="module")
def truth(sim):
    return read_truth(sim)


def decode_grey(path):
    with av.open(str(path)) as c:
        return [f.to_ndarray(format="gray") for f in c.decode(video=0)]


def blob_centroid(grey, uv, half=9):
    """Intensity-weighted centroid of the bright blob nearest `uv`: threshold halfway between
    the local background and the peak, weights above the threshold."""
    x0, y0 = int(round(uv[0])), int(round(uv[1]))
    p = grey[y0 - half:y0 + half + 1, x0 - half:x0 + half + 1].astype(float)
    thr = 0.5 * (np.median(p) + p.max())
    lab, _ = ndimage.label(p > thr)
    centre = lab[half - 2:half + 3, half - 2:half + 3]
    ids = centre[centre > 0]
    if len(ids) == 0:
        return np.array([np.nan, np.nan])
    w = np.where(lab == np.bincount(ids).argmax(), p - thr, 0.0)
    yy, xx = np.mgrid[-half:half + 1, -half:half + 1]
    return np.array([(w * xx).sum() / w.sum() + x0, (w * yy).sum() / w.sum() + y0])


def test_session_folder_is_a_valid_session(sim):
    session = load_session(sim)
    assert set(session.views) == {"left", "right"}
    assert session.cameras["left"].start_frame == 0
    assert session.cameras["right"].start_frame == 3
    assert session.prompts == ("papa", "tite")
    assert session.markers[:5] == ("P1", "P2", "P3", "P4", "P2b") and len(session.markers) == 20
    assert session.audio.name == "audio.wav"
    helmet = json.loads((sim / "helmet.json").read_text())
    assert np.allclose(session.helmet_array(), [helmet["points"][f"R{i}"] for i in range(1, 16)])


def test_truth_layout(truth, sim):
    raw = truth.raw
    for key in ("version", "fps", "n_frames", "start_frame", "cameras", "markers", "head", "world",
                "head_pose", "image", "segmentation", "realisations"):
        assert key in raw, key
    n = raw["n_frames"]
    assert truth.head.shape == (n, 20, 3) and truth.world.shape == (n, 20, 3)
    assert len(raw["head_pose"]) == n
    for view in ("left", "right"):
        cam = raw["cameras"][view]
        assert np.array(cam["K"]).shape == (3, 3) and len(cam["dist"]) == 5
        assert np.array(cam["P"]).shape == (3, 4)
        assert all(len(raw["image"][view][m]) == n for m in raw["markers"])
    r = raw["realisations"][0]
    for key in ("word", "word_index", "phone", "start_s", "end_s", "left", "right", "viseme",
                "target_s", "target"):
        assert key in r
    assert len(r["target"]) == 12


def test_video_frame_counts_follow_start_frames(sim, truth):
    for view in ("left", "right"):
        with av.open(str(sim / f"{view}.mp4")) as c:
            n = sum(1 for _ in c.decode(video=0))
        assert n == truth.n_frames - truth.start_frame[view]
    assert np.all(np.isnan(truth.image["right"][:3]))


def test_image_is_the_distorted_projection_of_world(truth):
    for view, cam in truth.cameras.items():
        rvec, _ = cv2.Rodrigues(cam.R)
        uv, _ = cv2.projectPoints(truth.world.reshape(-1, 3), rvec, cam.t, cam.K, cam.dist)
        uv = uv.reshape(truth.world.shape[:2] + (2,))
        seen = np.isfinite(truth.image[view][..., 0])
        assert seen.sum() > 1000
        assert np.max(np.abs(uv[seen] - truth.image[view][seen])) < 1e-3
        # P = K [R | t] projects to undistorted pixels
        P = np.array(truth.raw["cameras"][view]["P"])
        X = np.concatenate([truth.world[seen], np.ones((seen.sum(), 1))], axis=1)
        x = X @ P.T
        und = cv2.undistortPoints(truth.image[view][seen].reshape(-1, 1, 2), cam.K, cam.dist,
                                  P=cam.K).reshape(-1, 2)
        assert np.percentile(np.linalg.norm(x[:, :2] / x[:, 2:] - und, axis=1), 99) < 0.01


def test_head_pose_maps_head_to_world(truth):
    R, t = truth.head_R, truth.head_t
    assert np.allclose(np.einsum("nij,nkj->nik", R, R), np.eye(3), atol=1e-6)
    assert np.allclose(np.linalg.det(R), 1.0)
    world = np.einsum("nij,nmj->nmi", R, truth.head) + t[:, None]
    assert np.max(np.abs(world - truth.world)) < 2e-3
    helmet = truth.head[:, 5:]
    assert np.allclose(helmet, helmet[0], atol=1e-6)      # helmet rigid in the head frame
    # involuntary motion: the head moves in the world, by a few degrees and millimetres
    angle = np.degrees(np.arccos(np.clip((np.einsum("nii->n", R[0].T @ R) - 1) / 2, -1, 1)))
    assert 0.3 < angle.max() < 10
    assert 0.3 < np.linalg.norm(t - t[0], axis=1).max() < 15


def test_visibility_of_markers(truth):
    seen = {v: np.isfinite(truth.image[v][..., 0]) for v in truth.image}
    frames = slice(truth.start_frame["right"], None)
    for v in seen:
        assert seen[v][frames, 5:].sum(axis=1).min() >= 9, v   # enough R points to calibrate
        assert seen[v][frames, :4].mean() > 0.9                 # P1..P4 mostly seen in both views
    p2b = truth.index("P2b")
    assert not seen["left"][:, p2b].any() and seen["right"][frames, p2b].mean() > 0.9
    # R points on the far side of the helmet are hidden
    assert not seen["left"][:, truth.index("R12")].any()
    assert not seen["right"][:, truth.index("R9")].any() or not seen["left"][:, truth.index("R1")].any()


def test_dots_in_decoded_frames_are_where_truth_says(sim, truth):
    errors = []
    for view in ("left", "right"):
        frames = decode_grey(sim / f"{view}.mp4")
        s0 = truth.start_frame[view]
        for i in range(0, len(frames), 9):
            uv_all = truth.image[view][i + s0]
            for uv in uv_all[np.isfinite(uv_all[:, 0])]:
                errors.append(np.linalg.norm(blob_centroid(frames[i], uv) - uv))
    errors = np.array(errors)
    assert len(errors) > 300 and np.all(np.isfinite(errors))
    assert np.median(errors) < 0.15
    assert np.percentile(errors, 90) < 0.3


def test_dot_sizes_are_6_to_12_px(sim, truth):
    """Half-maximum extent of every dot, across its row and its column: 6-12 px (the face's
    dots, on a curved surface seen obliquely, may be foreshortened to 3 px one way)."""
    k = 40
    for view in ("left", "right"):
        g = decode_grey(sim / f"{view}.mp4")[k - truth.start_frame[view]].astype(float)
        face = []
        for j, marker in enumerate(truth.markers):
            uv = truth.image[view][k, j]
            if not np.isfinite(uv[0]):
                continue
            x, y = int(round(uv[0])), int(round(uv[1]))
            patch = g[y - 12:y + 13, x - 12:x + 13]
            thr = 0.5 * (np.median(patch) + patch[12, 12])
            extent = (np.count_nonzero(patch[12] > thr), np.count_nonzero(patch[:, 12] > thr))
            if marker.startswith("R"):
                assert 6 <= min(extent) and max(extent) <= 12, (view, marker, extent)
            else:
                assert 3 <= min(extent) and max(extent) <= 12, (view, marker, extent)
                face.append(max(extent))
        assert 6 <= np.median(face) <= 12, (view, face)


def test_segmentation_matches_audio(sim, truth):
    audio, sr = sf.read(sim / "audio.wav", dtype="float32")
    seg = truth.segmentation
    words = [w for w in seg["words"] if w[2]]
    assert [w[2] for w in words] == ["papa", "tite"]
    assert seg["words"][0][0] == 0 and abs(seg["words"][-1][1] - len(audio) / sr) < 1e-3
    for a, b in zip(seg["words"], seg["words"][1:]):
        assert abs(a[1] - b[0]) < 1e-6                           # tiers tile the audio
    phones = [p for p in seg["phones"] if p[2]]
    assert [p[2] for p in phones] == ["p", "a", "p", "ɐ", "t", "i", "t", "ɪ"]

    def rms(s, e):
        x = audio[int(s * sr):int(e * sr)]
        return float(np.sqrt(np.mean(x ** 2))) if len(x) else 0.0
    for s, e, label in seg["words"]:
        if label:
            assert rms(s, e) > 0.02
        else:
            assert rms(s + 0.01, e - 0.01) < 2e-3                 # silence in pauses
    vowels = [p for p in phones if p[2] in ("a", "i")]
    assert all(rms(s, e) > 0.05 for s, e, _ in vowels)
    for w in words:                                               # phones tile each word
        inside = [p for p in phones if w[0] - 1e-9 <= p[0] and p[1] <= w[1] + 1e-9]
        assert abs(inside[0][0] - w[0]) < 1e-6 and abs(inside[-1][1] - w[1]) < 1e-6


def test_labels_are_close_to_truth(sim, truth):
    session = load_session(sim)
    labels = load_labels(session)
    frame = max(truth.start_frame.values())
    for view in ("left", "right"):
        assert labels.frame[view] == frame
        got = labels.array(view, truth.markers)
        want = truth.image[view][frame]
        assert np.array_equal(np.isfinite(got[:, 0]), np.isfinite(want[:, 0]))
        d = np.linalg.norm(got - want, axis=1)[np.isfinite(want[:, 0])]
        assert d.max() <= 2.0 and d.mean() > 0.05


def test_planted_targets_are_stationary_points_of_the_trajectories(truth):
    fps = truth.fps
    t = np.arange(truth.n_frames) / fps
    for r in truth.realisations:
        k = int(round(r["target_s"] * fps))
        if not 1 <= k < truth.n_frames - 1:
            continue
        # near the target the 12-D trajectory is flat and equals the target
        traj = truth.head[k - 1:k + 2, :4].reshape(3, 12)
        assert np.max(np.abs(traj[1] - r["target"])) < 0.6, r
        if r["phone"] == "p":
            assert r["start_s"] - 2 / fps <= r["target_s"] < r["start_s"]   # before the onset
        else:
            assert r["start_s"] - 2 / fps <= r["target_s"] <= r["end_s"]
    assert t[-1] >= truth.realisations[-1]["end_s"] - 1 / fps


def test_tmj_model_recovers_the_jaw(truth):
    """Eqs. 2-4 on P4 give the planted angle and translation; Eqs. 5-7 leave the lower lip's own motion."""
    tmj = truth.raw["tmj"]
    c = np.array(tmj["centre_rest"])
    p4 = truth.head[:, truth.index("P4")]
    p3 = truth.head[:, truth.index("P3")]
    theta4 = np.arctan2(p4[:, 2] - c[2], p4[:, 1] - c[1])                       # Eq. 2
    assert np.allclose(theta4, tmj["angle"], atol=1e-4)
    rest = truth.raw["face_rest"]
    r4 = np.hypot(rest["P4"][1] - c[1], rest["P4"][2] - c[2])                   # Eq. 4
    ty = p4[:, 1] - c[1] - r4 * np.cos(theta4)                                  # Eq. 3
    tz = p4[:, 2] - c[2] - r4 * np.sin(theta4)
    assert np.allclose(np.stack([ty, tz], 1), tmj["translation"], atol=1e-3)
    r3 = np.hypot(rest["P3"][1] - c[1], rest["P3"][2] - c[2])                   # Eq. 6
    th0 = np.arctan2(rest["P4"][2] - c[2], rest["P4"][1] - c[1])
    theta3 = theta4 - th0 + np.arctan2(rest["P3"][2] - c[2], rest["P3"][1] - c[1])   # Eq. 7
    r3y, r3z = r3 * np.cos(theta3) + ty, r3 * np.sin(theta3) + tz               # Eq. 5
    own = np.stack([p3[:, 1] - r3y - c[1], p3[:, 2] - r3z - c[2]], 1)
    assert np.allclose(own, np.array(truth.raw["lower_lip_own"])[:, 1:], atol=1e-3)
    # the jaw opens for [a] by about 8-12 mm at the chin
    a = [r for r in truth.realisations if r["phone"] == "a"][0]
    k = int(round(a["target_s"] * truth.fps))
    assert 7 < np.linalg.norm(p4[k] - rest["P4"]) < 14


def test_same_seed_same_session_other_seed_other_session(tmp_path):
    opts = SimulationOptions(occlusion_rate=0.0, lead_s=0.2)
    a = simulate_session(tmp_path / "a", corpus="papa", seed=5, options=opts)
    b = simulate_session(tmp_path / "b", corpus="papa", seed=5, options=opts)
    c = simulate_session(tmp_path / "c", corpus="papa", seed=6, options=opts)
    ta, tb, tc = (json.loads((p / "truth.json").read_text()) for p in (a, b, c))
    assert ta == tb
    assert ta["world"] != tc["world"]
    fa, fb = decode_grey(a / "left.mp4"), decode_grey(b / "left.mp4")
    assert len(fa) == len(fb)
    assert max(np.abs(x.astype(int) - y).max() for x, y in zip(fa, fb)) <= 2
    assert (a / "audio.wav").read_bytes() == (b / "audio.wav").read_bytes()


def test_options_switch_labels_and_head_motion(tmp_path):
    opts = SimulationOptions(labels=False, head_motion=False, right_start_frame=5, lead_s=0.2)
    out = simulate_session(tmp_path / "s", corpus=["papa"], seed=1, options=opts)
    assert not (out / "labels.json").exists()
    tr = read_truth(out)
    assert tr.start_frame == {"left": 0, "right": 5}
    assert np.allclose(tr.head_R, tr.head_R[0]) and np.allclose(tr.head_t, tr.head_t[0])


def test_cancel_leaves_nothing(tmp_path):
    with pytest.raises(Cancelled):
        simulate_session(tmp_path / "s", corpus="papa", progress=lambda done, total: done < 5)
    assert not (tmp_path / "s").exists()
    assert list(tmp_path.iterdir()) == []


def test_bad_requests_raise_clear_errors(tmp_path, sim):
    with pytest.raises(WorkbenchError, match="not in the corpus"):
        simulate_session(tmp_path / "x", corpus="papa,xyzzy")
    with pytest.raises(WorkbenchError, match="fps"):
        simulate_session(tmp_path / "x", corpus="papa", options=SimulationOptions(fps=0))
    with pytest.raises(WorkbenchError, match="not empty"):
        simulate_session(sim, corpus="papa")
    # overwrite replaces a session folder only, never an unrelated folder or a file
    other = tmp_path / "notes"
    other.mkdir()
    (other / "thesis.txt").write_text("keep me")
    with pytest.raises(WorkbenchError, match="holds no session.json"):
        simulate_session(other, corpus="papa", overwrite=True)
    assert (other / "thesis.txt").read_text() == "keep me"
    with pytest.raises(WorkbenchError, match="is a file, not a session folder"):
        simulate_session(other / "thesis.txt", corpus="papa", overwrite=True)
    assert (other / "thesis.txt").read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes"]


def test_corpus():
    words = corpus_words()
    assert len(words) == 102
    assert sum(w.kind == "CVCV" for w in words) == 81 and sum(w.kind == "VV" for w in words) == 21
    rng = np.random.default_rng(0)
    full = select_words("full", rng=rng)
    assert sorted(w.word for w in full) == sorted(w.word for w in words)
    assert [w.word for w in full] != [w.word for w in words]
    assert len(select_words("demo", rng=rng)) == 12
    assert [w.phones for w in select_words("lhalhe,rara", rng=rng)] == [
        ("ʎ", "a", "ʎ", "ɪ"), ("ɣ", "a", "ɾ", "ɐ")]


def test_cli_simulate_then_info(tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["simulate", str(out), "--corpus", "papa", "--seed", "1", "--quiet"]) == 0
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "papa" in text and "truth.json" in text
    assert main(["simulate", str(out), "--corpus", "papa"]) == 2
    assert main(["simulate", str(tmp_path / "bad"), "--corpus", "nonsense"]) == 2
    err = capsys.readouterr().err
    assert "not empty" in err and "not in the corpus" in err and "Traceback" not in err


def test_planted_visemes_are_separable():
    """Distinct visemes of one phoneme differ by far more than the realisation noise, and the
    non-extreme vowels lie nearest the vocalic viseme the paper assigns them (Section 3.5)."""
    from itertools import combinations

    from analysis.simulate.articulation import (CONSONANT_VISEMES, NOISE_MM, VISEME_PARAMS,
                                                target_vector)
    from analysis.simulate.geometry import default_face
    face = default_face()
    T = {k: target_vector(np.array([v]), face)[0] for k, v in VISEME_PARAMS.items()}
    rng = np.random.default_rng(0)
    noisy = target_vector(np.array(VISEME_PARAMS["t1"]) + rng.normal(0, NOISE_MM, (500, 8)), face)
    noise = np.linalg.norm(noisy - T["t1"], axis=1).mean()
    assert noise < 1.2
    groups: dict[str, list[str]] = {}
    for v in set(CONSONANT_VISEMES.values()) | {"i1", "i2"}:
        groups.setdefault(v[:-1], []).append(v)
    for members in groups.values():
        for a, b in combinations(members, 2):
            assert np.linalg.norm(T[a] - T[b]) > 3.5 * noise, (a, b)
    vocalic = ["i1", "i2", "a", "u", "ɪ", "ɐ", "ʊ"]
    for vowel, nearest in {"e": "ɐ", "ɛ": "a", "ɔ": "ɐ", "o": "u"}.items():
        d = {v: np.linalg.norm(T[vowel] - T[v]) for v in vocalic}
        assert min(d, key=d.get) == nearest, (vowel, d)
    # every consonant is planted in all 12 contexts of the corpus
    for c in "ptkfsʃlʎ":
        ctxs = [k for k in CONSONANT_VISEMES if k.strip("iaue") == c]
        assert len(ctxs) == 12, c


def test_interlaced_session_holds_two_fields_per_frame(tmp_path):
    from analysis.session.video import split_field
    opts = SimulationOptions(interlaced=True, occlusion_rate=0.0, lead_s=0.3)
    out = simulate_session(tmp_path / "il", corpus="papa", seed=2, options=opts)
    session = load_session(out)
    assert session.interlaced and session.fps == 50.0
    truth = read_truth(out)
    with av.open(str(out / "left.mp4")) as c:
        assert float(c.streams.video[0].average_rate) == 25.0
        frames = [f.to_ndarray(format="gray") for f in c.decode(video=0)]
    assert len(frames) == truth.n_frames // 2
    errors = []
    for j in range(2, len(frames), 4):
        for parity in (0, 1):
            field = split_field(frames[j], parity)
            for uv in truth.image["left"][2 * j + parity]:
                if np.isfinite(uv[0]):
                    errors.append(np.linalg.norm(blob_centroid(field, uv) - uv))
    assert len(errors) > 100
    assert np.median(errors) < 0.2 and np.percentile(errors, 90) < 0.4


def test_full_corpus_gives_the_papers_realisation_counts():
    """Section 3: each consonant 18 realisations in 12 contexts, each tonic vowel 30, each
    post-tonic vowel 34, each non-extreme vowel 3, when every stimulus is said once."""
    from collections import Counter

    from analysis.simulate.articulation import viseme_of
    counts, contexts = Counter(), {}
    for w in corpus_words():
        for i, ph in enumerate(w.phones):
            counts[ph] += 1
            contexts.setdefault(ph, set()).add(viseme_of(w.phones, i)[1])
    for c in "ptkfsʃlʎ":
        assert counts[c] == 18 and len(contexts[c]) == 12, c
    assert counts["ɣ"] + counts["ɾ"] == 18
    for v in "iau":
        assert counts[v] == 30, v
    for v in "ɪɐʊ":
        assert counts[v] == 34, v
    for v in "eɛɔo":
        assert counts[v] == 3, v


def test_plan_gives_the_rendered_sessions_truth(sim, truth):
    from analysis.simulate import plan_session
    plan = plan_session(corpus=WORDS, seed=3)
    assert json.loads(json.dumps(plan.truth())) == truth.raw


def test_planted_visemes_are_found_again_by_kmeans_on_the_full_corpus():
    """On the planted targets of the 102 stimuli, K-means with each phoneme's number of
    visemes groups the realisations exactly as planted (Section 3.5's clustering)."""
    from collections import defaultdict

    from sklearn.cluster import KMeans
    from sklearn.metrics import adjusted_rand_score

    from analysis.simulate import plan_session
    plan = plan_session(corpus="full", seed=4)
    groups = defaultdict(list)
    for r in plan.realisations:
        groups["r" if r.phone in "ɣɾ" else r.phone].append((r.target, r.viseme))
    split = 0
    for phone, rows in groups.items():
        labels = [v for _, v in rows]
        k = len(set(labels))
        if k < 2:
            continue
        X = np.array([t for t, _ in rows])
        found = KMeans(k, n_init=10, random_state=0).fit_predict(X)
        assert adjusted_rand_score(labels, found) == 1.0, phone
        split += 1
    assert split == 10          # p f t s l ʃ ʎ k r and the tonic i
