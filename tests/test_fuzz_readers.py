"""Every reader of a file a person hands in answers malformed input with its one-line
error (exit code 2), never a traceback: property-based tests with hypothesis (issue 15).

Each case is a mutation of a valid file (``tests/_fuzz_readers.py``): byte flips,
truncation, another encoding, deleted keys, wrong types, numbers as strings, NaN, huge
values, words for numbers. ``benchmarks/fuzz_readers.py`` runs 10^4 and more a reader.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests._fuzz_readers import READERS, Reader, available, mutate, prepare, run_case

CASES = 200
FEWER = {"visemes.json": 150}       # its schema check takes ~25 ms a case


@pytest.fixture(scope="module")
def prepared(tmp_path_factory):
    made = {}

    def get(name):
        if name not in made:
            reader = READERS[name]
            if not available(reader):
                pytest.skip(f"{name}: its sample file is not here (shared data)")
            made[name] = prepare(reader, tmp_path_factory.mktemp(name.replace(" ", "_")))
        return made[name]
    return get


@pytest.mark.parametrize("name", list(READERS))
def test_malformed_files_are_refused_in_one_line(name, prepared):
    reader = READERS[name]
    path, valid = prepared(name)

    @settings(max_examples=FEWER.get(name, CASES), deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow])
    @given(st.randoms(use_true_random=False))
    def case(rnd: random.Random):
        outcome = run_case(reader, path, valid, mutate(valid, reader.kind, rnd))
        assert outcome.ok, f"{name}: {outcome.what}\n{outcome.detail}"

    case()


def test_the_check_sees_a_reader_that_raises(tmp_path):
    """A reader raising anything but its one-line error is a failure of the case."""
    def bad_read(path):
        return {"a": 1}["b"]

    reader = Reader("broken", "json", READERS["helmet.json"].make, bad_read)
    outcome = run_case(reader, tmp_path / "x.json", b"{}", b"{}")
    assert not outcome.ok and outcome.what.startswith("KeyError at")


def test_the_mutations_change_the_file():
    valid = b'{"units": "mm", "points": {"R1": [1, 2, 3]}}'
    rnd = random.Random(0)
    changed = sum(mutate(valid, "json", rnd) != valid for _ in range(200))
    assert changed >= 190
