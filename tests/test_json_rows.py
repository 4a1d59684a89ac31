"""The incremental JSON encoding of a segmentation's store form: the very text json.dumps
gives after any sequence of edits, with only the changed rows encoded again; and the text
stored as it is by the project store."""

from __future__ import annotations

import json
import random

import pytest

from analysis.session.json_rows import RowsEncoder
from analysis.session.store import ProjectStore


def _form(n: int) -> dict:
    rows = [[0.01 * i, 0.01 * (i + 1), "aé"[i % 2]] for i in range(n)]
    return {"words": rows[::3], "phones": rows, "aligner": "x",
            "confidence": [[r[0], 0.5] for r in rows[1:]]}


def test_the_text_is_json_dumps_after_random_edits():
    rng = random.Random(1)
    enc = RowsEncoder()
    data = _form(200)
    assert enc.encode(data) == json.dumps(data, ensure_ascii=False)
    for _ in range(300):
        new = dict(data)
        key = rng.choice(["words", "phones", "confidence"])
        rows = list(new[key])
        i = rng.randrange(len(rows))
        op = rng.choice(["change", "insert", "delete", "nan"])
        if op == "change":
            rows[i] = [rows[i][0] + 0.001, *rows[i][1:]]
        elif op == "insert":
            rows.insert(i, [rows[i][0], rows[i][0], "ʃ\"\\"])
        elif op == "delete" and len(rows) > 40:
            del rows[i]
        elif op == "nan":
            rows[i] = [float("nan"), *rows[i][1:]]
        new[key] = rows
        if rng.random() < 0.05:
            new.pop("aligner", None)
        data = new
        assert enc.encode(data) == json.dumps(data, ensure_ascii=False, allow_nan=True)


def test_only_the_changed_rows_are_encoded_again():
    enc = RowsEncoder()
    data = _form(3000)
    enc.encode(data)
    assert enc.rows_encoded == 1000 + 3000 + 2999
    moved = dict(data, phones=list(data["phones"]))
    moved["phones"][1500] = [15.0, 15.004, "a"]
    moved["phones"][1501] = [15.004, 15.02, "é"]
    assert enc.encode(moved) == json.dumps(moved, ensure_ascii=False)
    assert enc.rows_encoded == 2
    shorter = dict(moved, phones=moved["phones"][:700] + moved["phones"][701:])
    assert enc.encode(shorter) == json.dumps(shorter, ensure_ascii=False)
    assert enc.rows_encoded == 0                  # a deletion: nothing new to encode
    enc.clear()
    enc.encode(shorter)
    assert enc.rows_encoded == 1000 + 2999 + 2999


@pytest.mark.parametrize("data", [[1, 2], {1: "a"}, {"a": []}, {}, "text"])
def test_other_documents_are_encoded_whole(data):
    assert RowsEncoder().encode(data) == json.dumps(data, ensure_ascii=False)


def test_the_store_keeps_the_text_given(tmp_path):
    data = _form(100)
    text = RowsEncoder().encode(data)
    with ProjectStore(tmp_path / "project.sqlite") as store:
        store.put_segmentation(data, text=text)
        assert store.get_segmentation() == data
        row = store._conn.execute("SELECT data FROM documents WHERE kind='segmentation'"
                                  ).fetchone()
        assert row[0] == text
