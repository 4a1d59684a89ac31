"""Praat TextGrid and Audacity label files.

Writing goes through praatio's text-form writers (long and short forms, times written with
``repr`` so they read back exactly). Reading is strict and does not use praatio's parser,
which silently stops at the first malformed entry of a short-form file (a half import) and
strips the labels: :func:`read_textgrid` reads both text forms the way Praat does (it keeps
only numbers, quoted strings and ``<flags>``; ``!`` comments and ``[...]`` indices are
skipped), checks every count and time, reports the line of the first problem, and returns
nothing unless the whole file is good. UTF-8 (with or without BOM), UTF-16 (with BOM, or
without one when the file starts with ASCII) and, as Praat does, ISO Latin-1 are read.
"""

from __future__ import annotations

import bisect
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from analysis.errors import WorkbenchError
from analysis.session.files import atomic_text
from analysis.speech.segmentation import EPS, Interval, Segmentation

__all__ = ["Tier", "TextGrid", "read_textgrid", "write_textgrid", "textgrid_to_segmentation",
           "segmentation_to_textgrid", "read_audacity_labels", "write_audacity_labels",
           "import_segmentation", "decode_text"]

WORD_TIER_NAMES = ("words", "word", "palavras", "mots", "wrd")
PHONE_TIER_NAMES = ("phones", "phone", "phons", "phonemes", "phoneme", "segments", "fonemas",
                    "phn")


@dataclass
class Tier:
    """One tier: ``kind`` is ``"interval"`` (entries ``(start, end, label)``) or ``"point"``
    (entries ``(time, label)``)."""

    name: str
    kind: str
    xmin: float
    xmax: float
    entries: list[tuple] = field(default_factory=list)

    def intervals(self) -> list[Interval]:
        """The entries of an interval tier as :class:`Interval` records."""
        if self.kind != "interval":
            raise WorkbenchError(f"tier {self.name!r} is a point tier, not an interval tier")
        return [Interval(a, b, lab) for a, b, lab in self.entries]


@dataclass
class TextGrid:
    """A TextGrid: time range and tiers in file order."""

    xmin: float
    xmax: float
    tiers: list[Tier] = field(default_factory=list)

    @property
    def names(self) -> list[str]:
        """Tier names in file order."""
        return [t.name for t in self.tiers]

    def tier(self, name: str) -> Tier:
        """The tier called `name` (WorkbenchError listing the names if none is)."""
        for t in self.tiers:
            if t.name == name:
                return t
        raise WorkbenchError(f"the TextGrid has no tier {name!r} (it has "
                             f"{', '.join(repr(n) for n in self.names) or 'none'})")


# ---- decoding -------------------------------------------------------------------------------

def decode_text(data: bytes, *, path: str | Path | None = None) -> str:
    """Text of a file: UTF-8 (BOM or not), UTF-16 (BOM, or ASCII-first without one), else
    ISO Latin-1 as Praat reads it. Newlines are normalised to ``\\n``."""
    if data.startswith(b"\xef\xbb\xbf"):
        if not _utf8(data[3:]):
            raise WorkbenchError("file has a UTF-8 byte-order mark but is not UTF-8", path=path)
        text = data[3:].decode("utf-8")
    elif data.startswith((b"\xff\xfe", b"\xfe\xff")):
        try:
            text = data.decode("utf-16")
        except UnicodeDecodeError as e:
            raise WorkbenchError(f"broken UTF-16 text at byte {e.start}", path=path) from None
    elif len(data) >= 2 and (data[0] == 0) != (data[1] == 0):
        codec = "utf-16-be" if data[0] == 0 else "utf-16-le"
        try:
            text = data.decode(codec)
        except UnicodeDecodeError as e:
            raise WorkbenchError(f"broken UTF-16 text at byte {e.start}", path=path) from None
    elif _utf8(data):
        text = data.decode("utf-8")
    else:
        text = data.decode("latin-1")
    return text.replace("\r\n", "\n").replace("\r", "\n")


def _utf8(data: bytes) -> bool:
    try:
        data.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


# ---- reading --------------------------------------------------------------------------------

_TOKEN = re.compile(r'"(?:[^"]|"")*"|![^\n]*|\[[^\]\n]*\]|<[A-Za-z]+>|[^\s"\[!<]+')


class _Tokens:
    """Numbers, strings and flags of a Praat text file, with their line numbers."""

    def __init__(self, text: str, path):
        self.path = path
        newlines = [m.start() for m in re.finditer("\n", text)]
        self.items: list[tuple[str, object, int]] = []
        after_equals = False
        for m in _TOKEN.finditer(text):
            tok = m.group()
            line = bisect.bisect_left(newlines, m.start()) + 1
            value_expected, after_equals = after_equals, tok == "="
            if tok[0] == '"':
                self.items.append(("string", tok[1:-1].replace('""', '"'), line))
            elif tok[0] in "![":
                continue
            elif tok[0] == "<":
                self.items.append(("flag", tok[1:-1], line))
            else:
                try:
                    value = float(tok)
                except ValueError:
                    # a word where the long form's "key = value" has its value (xmax = banana)
                    if tok[0].isdigit() or tok[0] in "+-." or value_expected:
                        self.items.append(("bad", tok, line))
                    continue
                self.items.append(("number", value, line))
        self.pos = 0
        self.last_line = self.items[-1][2] if self.items else 1

    def take(self, kind: str, what: str):
        """The next token, which must be of `kind`; `what` names it in the error."""
        if self.pos >= len(self.items):
            raise WorkbenchError(f"the file ends before {what}", path=self.path,
                                 line=self.last_line)
        k, value, line = self.items[self.pos]
        if k != kind:
            shown = f"{value!r}" if k != "bad" else f"{value!r} (not a number)"
            raise WorkbenchError(f"expected {what} ({'a ' + kind if kind != 'flag' else 'a <flag>'}"
                                 f"), found {shown}", path=self.path, line=line)
        self.pos += 1
        if kind == "number" and not math.isfinite(value):
            raise WorkbenchError(f"{what} is not a finite number", path=self.path, line=line)
        return value, line

    def count(self, what: str) -> int:
        """The next token as a whole, non-negative number."""
        value, line = self.take("number", what)
        if value < 0 or value != int(value):
            raise WorkbenchError(f"{what} must be a whole number, found {value:g}",
                                 path=self.path, line=line)
        return int(value)


def read_textgrid(path: str | Path) -> TextGrid:
    """Read a Praat TextGrid in the long or short text form.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    TextGrid
        Every tier, every label exactly as written (quotes unescaped) and every time.

    Raises
    ------
    WorkbenchError
        Naming the file and the line of the first problem: a missing or non-numeric value,
        a count that does not match the entries, intervals out of order or overlapping,
        times outside the tier. Nothing is returned from a bad file.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise WorkbenchError(f"cannot read TextGrid: {e.strerror}", path=path) from None
    if data.startswith(b"ooBinaryFile"):
        raise WorkbenchError("binary TextGrid files are not supported: save it from Praat "
                             "as a text file", path=path)
    return parse_textgrid(decode_text(data, path=path), path=path)


def parse_textgrid(text: str, *, path: str | Path | None = None) -> TextGrid:
    """Parse the text of a TextGrid file (see :func:`read_textgrid`)."""
    toks = _Tokens(text, path)
    if not toks.items or toks.items[0][0] != "string":
        raise WorkbenchError('not a Praat text file: it does not begin with '
                             'File type = "ooTextFile"', path=path,
                             line=toks.items[0][2] if toks.items else 1)
    file_type, line = toks.take("string", 'the file type "ooTextFile"')
    if file_type != "ooTextFile":
        raise WorkbenchError(f"not a Praat text file (file type {file_type!r})", path=path,
                             line=line)
    cls, line = toks.take("string", 'the object class "TextGrid"')
    if cls != "TextGrid":
        raise WorkbenchError(f"not a TextGrid (object class {cls!r})", path=path, line=line)
    xmin, _ = toks.take("number", "the start time xmin")
    xmax, line = toks.take("number", "the end time xmax")
    if xmax < xmin:
        raise WorkbenchError(f"xmax {xmax:g} is before xmin {xmin:g}", path=path, line=line)
    flag, line = toks.take("flag", "<exists> or <absent>")
    if flag not in ("exists", "absent"):
        raise WorkbenchError(f"unknown flag <{flag}>", path=path, line=line)
    tg = TextGrid(xmin, xmax)
    if flag == "absent":
        n_tiers = 0
    else:
        n_tiers = toks.count("the number of tiers")
    for k in range(n_tiers):
        where = f"tier {k + 1}"
        kind, line = toks.take("string", f"the class of {where}")
        if kind not in ("IntervalTier", "TextTier"):
            raise WorkbenchError(f"{where} has unknown class {kind!r}", path=path, line=line)
        name, _ = toks.take("string", f"the name of {where}")
        where = f"tier {k + 1} ({name!r})"
        t0, _ = toks.take("number", f"the start time of {where}")
        t1, line = toks.take("number", f"the end time of {where}")
        if t1 < t0:
            raise WorkbenchError(f"{where} ends before it starts", path=path, line=line)
        n = toks.count(f"the number of entries of {where}")
        tier = Tier(name, "interval" if kind == "IntervalTier" else "point", t0, t1)
        last = t0
        for i in range(n):
            if tier.kind == "interval":
                a, line = toks.take("number", f"the start of interval {i + 1} of {where}")
                b, _ = toks.take("number", f"the end of interval {i + 1} of {where}")
                label, _ = toks.take("string", f"the text of interval {i + 1} of {where}")
                if b < a:
                    raise WorkbenchError(f"interval {i + 1} of {where} ends ({b:g} s) before "
                                         f"it starts ({a:g} s)", path=path, line=line)
                if a < last - EPS:
                    raise WorkbenchError(f"interval {i + 1} of {where} starts at {a:g} s, "
                                         f"before the previous one ends ({last:g} s)",
                                         path=path, line=line)
                if b > t1 + EPS:
                    raise WorkbenchError(f"interval {i + 1} of {where} ends at {b:g} s, after "
                                         f"the tier ({t1:g} s)", path=path, line=line)
                tier.entries.append((a, b, label))
                last = b
            else:
                a, line = toks.take("number", f"the time of point {i + 1} of {where}")
                label, _ = toks.take("string", f"the mark of point {i + 1} of {where}")
                if a < last - EPS and i > 0:
                    raise WorkbenchError(f"point {i + 1} of {where} is before the previous "
                                         f"one", path=path, line=line)
                tier.entries.append((a, label))
                last = a
        tg.tiers.append(tier)
    if toks.pos < len(toks.items):
        k, value, line = toks.items[toks.pos]
        raise WorkbenchError(f"unexpected {value!r} after the last tier (the header "
                             f"announces {n_tiers} tiers)", path=path, line=line)
    return tg


# ---- writing --------------------------------------------------------------------------------

def textgrid_text(textgrid: TextGrid, *, form: str = "long") -> str:
    """The text of `textgrid` in Praat's ``"long"`` or ``"short"`` text form (praatio)."""
    from praatio.utilities import textgrid_io

    formats = {"long": "long_textgrid", "short": "short_textgrid"}
    if form not in formats:
        raise WorkbenchError(f"TextGrid form must be long or short, not {form!r}")
    tiers = []
    for t in textgrid.tiers:
        if t.kind == "interval":
            entries = [(float(a), float(b), str(lab)) for a, b, lab in t.entries]
        else:
            entries = [(float(a), str(lab)) for a, lab in t.entries]
        tiers.append({"class": "IntervalTier" if t.kind == "interval" else "TextTier",
                      "name": t.name, "xmin": float(t.xmin), "xmax": float(t.xmax),
                      "entries": entries})
    tg = {"xmin": float(textgrid.xmin), "xmax": float(textgrid.xmax), "tiers": tiers}
    return textgrid_io.getTextgridAsStr(tg, formats[form], includeBlankSpaces=False,
                                        minimumIntervalLength=None)


def _write_atomic(path: Path, text: str, encoding: str = "utf-8") -> None:
    with atomic_text(path, newline="\n", encoding=encoding) as f:
        f.write(text)


def write_textgrid(path: str | Path, textgrid: TextGrid | Segmentation, *,
                   form: str = "long") -> Path:
    """Write a TextGrid (or a :class:`Segmentation`, as tiers words and phones) in UTF-8,
    atomically. `form` is ``"long"`` (Praat's "Save as text file") or ``"short"``."""
    if isinstance(textgrid, Segmentation):
        textgrid = segmentation_to_textgrid(textgrid)
    path = Path(path)
    _write_atomic(path, textgrid_text(textgrid, form=form))
    return path


# ---- segmentation <-> TextGrid -----------------------------------------------------------

def segmentation_to_textgrid(segmentation: Segmentation) -> TextGrid:
    """TextGrid with interval tiers ``words`` and ``phones`` (silences as empty intervals)."""
    d = segmentation.duration
    return TextGrid(0.0, d, [
        Tier(name, "interval", 0.0, d,
             [(i.start, i.end, i.label) for i in segmentation.intervals(name)])
        for name in ("words", "phones")])


def _find_tier(tg: TextGrid, wanted: str | None, names: tuple[str, ...], what: str,
               path) -> Tier | None:
    if wanted == "":
        return None
    if wanted is not None:
        try:
            return tg.tier(wanted)
        except WorkbenchError as exc:
            raise WorkbenchError(exc.message, path=path) from None
    for t in tg.tiers:
        if t.kind == "interval" and t.name.strip().lower() in names:
            return t
    return None


def textgrid_to_segmentation(textgrid: TextGrid, *, words_tier: str | None = None,
                             phones_tier: str | None = None,
                             path: str | Path | None = None) -> Segmentation:
    """The words and phones tiers of a TextGrid as a :class:`Segmentation`.

    Tiers are found by name (``words``/``word``..., ``phones``/``phone``/``phons``...) unless
    given; ``""`` names none. A missing word tier is empty (silence). A phone tier not found
    while the file has another interval tier (``fones``) is refused, naming the tiers: it
    may be the phones under another name (give `phones_tier`, or ``""`` for the words alone).
    """
    w = _find_tier(textgrid, words_tier, WORD_TIER_NAMES, "words", path)
    p = _find_tier(textgrid, phones_tier, PHONE_TIER_NAMES, "phones", path)
    tiers = ", ".join(repr(n) for n in textgrid.names) or "none"
    if w is None and p is None:
        raise WorkbenchError(f"no words or phones tier in the TextGrid (tiers: {tiers}): name "
                             "them with --words-tier NAME and --phones-tier NAME", path=path)
    others = [t for t in textgrid.tiers if t.kind == "interval" and t is not w]
    if p is None and phones_tier is None and others:
        raise WorkbenchError(f"no phones tier in the TextGrid (tiers: {tiers}): name it with "
                             "--phones-tier NAME (or --phones-tier '' to import the words "
                             "alone)", path=path)
    for t in (w, p):
        if t is not None and t.kind != "interval":
            raise WorkbenchError(f"tier {t.name!r} is a point tier", path=path)
    return Segmentation(w.entries if w else [], p.entries if p else [],
                        duration=textgrid.xmax, source=str(path) if path else None)


# ---- Audacity labels ------------------------------------------------------------------------

def read_audacity_labels(path: str | Path) -> list[Interval]:
    """Read an Audacity label track export (``start<TAB>end<TAB>label`` per line; the
    ``\\``-lines of spectral selections are skipped).

    Raises
    ------
    WorkbenchError
        With the line number, for a line that is not two times and a label, or for a label
        that ends before it starts. Nothing is returned from a bad file.
    """
    path = Path(path)
    try:
        text = decode_text(path.read_bytes(), path=path)
    except OSError as e:
        raise WorkbenchError(f"cannot read labels: {e.strerror}", path=path) from None
    out = []
    for n, line in enumerate(text.split("\n"), start=1):
        if not line.strip() or line.startswith("\\"):
            continue
        cells = line.split("\t")
        if len(cells) < 2:
            cells = line.split(None, 2)
        try:
            a, b = float(cells[0].replace(",", ".")), float(cells[1].replace(",", "."))
        except (ValueError, IndexError):
            raise WorkbenchError(f"expected 'start<TAB>end<TAB>label', found {line!r}",
                                 path=path, line=n) from None
        if not (math.isfinite(a) and math.isfinite(b)) or b < a:
            raise WorkbenchError(f"label ends ({b:g} s) before it starts ({a:g} s)",
                                 path=path, line=n)
        out.append(Interval(a, b, cells[2] if len(cells) > 2 else ""))
    return out


def write_audacity_labels(path: str | Path, intervals, *, include_silence: bool = False) -> Path:
    """Write intervals (Interval or [start, end, label]) as an Audacity label track; silent
    (empty-label) intervals are left out unless `include_silence`."""
    lines = []
    for r in intervals:
        a, b, lab = (r.start, r.end, r.label) if isinstance(r, Interval) else r
        if lab or include_silence:
            if "\t" in lab or "\n" in lab:
                raise WorkbenchError(f"label {lab!r} holds a tab or newline, which Audacity "
                                     f"label files cannot store")
            lines.append(f"{float(a)!r}\t{float(b)!r}\t{lab}\n")
    path = Path(path)
    _write_atomic(path, "".join(lines))
    return path


def import_segmentation(path: str | Path, *, duration: float | None = None,
                        words_tier: str | None = None,
                        phones_tier: str | None = None) -> Segmentation:
    """Read a segmentation from a TextGrid (``.TextGrid``) or from Audacity labels (``.txt``:
    one tier, taken as phones; ``words.txt`` / ``*_words.txt`` as words)."""
    path = Path(path)
    if path.suffix.lower() == ".textgrid":
        seg = textgrid_to_segmentation(read_textgrid(path), words_tier=words_tier,
                                       phones_tier=phones_tier, path=path)
        if duration is not None and abs(seg.duration - duration) > 1e-3:
            seg = Segmentation.from_dict(seg.to_dict(), duration=max(duration, seg.duration))
        return seg
    intervals = read_audacity_labels(path)
    rows = [[i.start, i.end, i.label] for i in intervals]
    if path.stem.lower().endswith("words"):
        return Segmentation(rows, [], duration=duration, source=str(path))
    return Segmentation([], rows, duration=duration, source=str(path))
