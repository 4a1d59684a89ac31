"""JSON text of a document made of long lists of rows, encoded again only where it changed.

A segmentation editor saves the whole store form of a segmentation (thousands of
``[start, end, label]`` rows) after each edit, and an edit changes a few rows: encoding the
whole document again was most of the cost of a save. :class:`RowsEncoder` keeps each row's
text from the previous document and encodes only the rows between the common head and tail
of the old and new lists. The text is the one ``json.dumps(data, ensure_ascii=False,
allow_nan=True)`` gives, character for character.

Rows are compared by value, so the lists handed in may be new ones each time; they must not
be changed in place after they were encoded (the encoder keeps a reference to them).
"""

from __future__ import annotations

import json
from typing import Any

MIN_ROWS = 32
"""Lists shorter than this are encoded whole (nothing to gain)."""


def _dumps(value: Any) -> str:
    return json.dumps(value, ensure_ascii=False, allow_nan=True)


class RowsEncoder:
    """Encode dictionaries as JSON, reusing the text of rows that did not change.

    Examples
    --------
    >>> enc = RowsEncoder()
    >>> rows = [[float(i), float(i + 1), "a"] for i in range(100)]
    >>> text = enc.encode({"phones": rows})
    >>> rows2 = rows[:50] + [[50.0, 51.5, "b"]] + rows[51:]
    >>> enc.encode({"phones": rows2}) == json.dumps({"phones": rows2})
    True
    >>> enc.rows_encoded
    1
    """

    def __init__(self) -> None:
        self._rows: dict[str, tuple[list, list[str]]] = {}
        #: Rows encoded by the last :meth:`encode` (the rest was reused).
        self.rows_encoded = 0

    def clear(self) -> None:
        """Forget every row kept (the next document is encoded whole)."""
        self._rows.clear()

    def encode(self, data: dict) -> str:
        """The JSON text of `data` (as ``json.dumps(data, ensure_ascii=False,
        allow_nan=True)``); a list value of at least :data:`MIN_ROWS` items under a text key
        reuses the text of the items equal to those at the same distance from the start or
        the end of that key's list in the previous document."""
        if not isinstance(data, dict) or not all(isinstance(k, str) for k in data):
            self.clear()
            return _dumps(data)
        self.rows_encoded = 0
        parts = []
        for key, value in data.items():
            if isinstance(value, list) and len(value) >= MIN_ROWS:
                body = "[" + ", ".join(self._encode_rows(key, value)) + "]"
            else:
                self._rows.pop(key, None)
                body = _dumps(value)
            parts.append(f"{_dumps(key)}: {body}")
        for key in set(self._rows) - set(data):
            del self._rows[key]
        return "{" + ", ".join(parts) + "}"

    def _encode_rows(self, key: str, rows: list) -> list[str]:
        old, texts = self._rows.get(key, ([], []))
        n, m = len(old), len(rows)
        if old is rows or old == rows:
            self._rows[key] = (rows, texts)
            return texts
        head, most = 0, min(n, m)
        while head < most and (old[head] is rows[head] or old[head] == rows[head]):
            head += 1
        tail = 0
        while tail < most - head and (old[n - 1 - tail] is rows[m - 1 - tail]
                                      or old[n - 1 - tail] == rows[m - 1 - tail]):
            tail += 1
        fresh = [_dumps(r) for r in rows[head:m - tail]]
        self.rows_encoded += len(fresh)
        new = texts[:head] + fresh + texts[n - tail:]
        self._rows[key] = (rows, new)
        return new
