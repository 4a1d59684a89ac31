"""A small simulated corpus for the batch tests: sessions without video, whose trajectories
and segmentation are the simulator's planted truth (plan_session)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from analysis.session.manifest import load_session
from analysis.session.store import open_store

WORDS = ["papa", "pupa", "pipe", "tata", "tite", "tuto", "lulo", "lala", "áe", "êa"]
ROOT = Path(__file__).resolve().parents[1]
HOLDER = """
import sys
sys.path.insert(0, {root!r})
from analysis.batch.lock import session_lock
with session_lock(sys.argv[1]):
    print("held", flush=True)
    sys.stdin.readline()
"""


def holder(folder: Path) -> subprocess.Popen:
    """Another process holding the session's lock (until its stdin is closed)."""
    p = subprocess.Popen([sys.executable, "-c", HOLDER.format(root=str(ROOT)), str(folder)],
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


ALL = ("track", "calibrate", "reconstruct", "segment", "targets", "visemes")


def make_session(folder: Path, seed: int, speaker: str, *, trajectories: bool = True) -> Path:
    from analysis.simulate import plan_session

    folder.mkdir(parents=True)
    plan = plan_session(corpus=WORDS, seed=seed)
    truth = plan.truth()
    shutil.copy(ROOT / "resources" / "helmet.json", folder / "helmet.json")
    (folder / "session.json").write_text(json.dumps(
        {"version": 1, "fps": truth["fps"], "cameras": {}, "n_frames": int(plan.head.shape[0]),
         "helmet": "helmet.json", "prompts": WORDS, "speaker": speaker}), encoding="utf-8")
    with open_store(load_session(folder)) as store:
        if trajectories:
            residual = np.zeros(plan.head.shape[:2])
            store.put_arrays("trajectories", {"head": plan.head, "residual_mm": residual},
                             {"markers": list(truth["markers"]), "fps": truth["fps"]})
        store.put_segmentation(truth["segmentation"])
    return folder


def make_corpus(root: Path) -> Path:
    """A corpus folder: ana (2 sessions), bea (1 session and 1 that cannot run)."""
    make_session(root / "ana-day1", 2, "ana")
    make_session(root / "ana-day2", 3, "ana")
    make_session(root / "bea-day1", 4, "bea")
    make_session(root / "bea-broken", 5, "bea", trajectories=False)
    return root


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> Path:
    """A corpus folder: ana (2 sessions), bea (1 session and 1 that cannot run)."""
    return make_corpus(tmp_path_factory.mktemp("corpus") / "corpus")


@pytest.fixture
def corpus(template, tmp_path) -> Path:
    """A copy of :func:`template` of the test's own."""
    shutil.copytree(template, tmp_path / "corpus")
    return tmp_path / "corpus"
