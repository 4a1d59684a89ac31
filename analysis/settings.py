"""Settings records: each field's range, unit, label and help in one place, and one validator.

A settings record is a dataclass whose fields are declared with :func:`setting`;
the choices of a string field are its ``Literal`` type. :func:`validate` checks
a record against those declarations, so the record's ``__post_init__`` only adds
the rules that tie fields together; the GUI's settings form and the command line
read the same declarations (:func:`describe`, :func:`choices`) to build their
controls and options.

Examples
--------
>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class Blur:
...     mode: typing.Literal["box", "gauss"] = "box"
...     sigma: float = setting(1.0, low=0, high=20, unit="px", label="blur sigma")
...     def __post_init__(self):
...         validate(self, "blur setting")
>>> Blur(sigma=3).sigma
3
>>> Blur(sigma=-1)
Traceback (most recent call last):
...
analysis.errors.WorkbenchError: blur setting 'sigma' must be between 0 and 20 px, got -1
>>> Blur(mode="median")
Traceback (most recent call last):
...
analysis.errors.WorkbenchError: blur setting 'mode' must be one of box, gauss, got 'median'
>>> describe(Blur, "sigma"), choices(Blur, "mode")
('blur sigma (px)', ('box', 'gauss'))
"""

from __future__ import annotations

import dataclasses
import functools
import numbers
import types
import typing
from typing import Any

from analysis.errors import WorkbenchError

_NO_DEFAULT = dataclasses.MISSING


def setting(default: Any = _NO_DEFAULT, *, factory: Any = None, low: float | None = None,
            above: float | None = None, high: float | None = None, unit: str = "",
            label: str = "", help: str = "", step: float | None = None,
            decimals: int | None = None) -> Any:
    """A dataclass field with its range, unit, label and help as metadata.

    Parameters
    ----------
    default : object, optional
        The default value (give `factory` instead for a mutable default).
    factory : callable, optional
        Makes the default (``dataclasses.field(default_factory=...)``).
    low, high : float, optional
        Smallest and largest value allowed (inclusive).
    above : float, optional
        The value must be greater than this (an exclusive lower bound).
    unit : str, optional
        Unit of the value ("px", "mm", "grey levels", ...).
    label : str, optional
        A few words naming the setting for a person (default: the field's name
        with spaces).
    help : str, optional
        One sentence for a tooltip (default: the record's docstring says it).
    step, decimals : optional
        Step and decimals of a spin box editing the value.

    Returns
    -------
    dataclasses.Field
    """
    meta = {"low": low, "above": above, "high": high, "unit": unit, "label": label,
            "help": help, "step": step, "decimals": decimals}
    meta = {k: v for k, v in meta.items() if v not in (None, "")}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@functools.lru_cache(maxsize=64)
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _without_none(hint: Any) -> tuple[Any, bool]:
    """``(X, True)`` for ``X | None`` or ``Optional[X]``; ``(hint, False)`` otherwise."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(hint)) == 2:
            return args[0], True
    return hint, False


def choices(cls: type, name: str) -> tuple:
    """The values a field of a settings record may take (its ``Literal``), or ``()``."""
    hint, _ = _without_none(_hints(cls)[name])
    return typing.get_args(hint) if typing.get_origin(hint) is typing.Literal else ()


def field_type(cls: type, name: str) -> Any:
    """The type of a field, ``X`` for ``X | None`` (``Literal`` types are kept)."""
    return _without_none(_hints(cls)[name])[0]


def describe(cls: type, name: str) -> str:
    """The label of a field for a person, with its unit: ``"min area (px)"``."""
    meta = {f.name: f.metadata for f in dataclasses.fields(cls)}[name]
    label = meta.get("label") or name.replace("_", " ")
    return f"{label} ({meta['unit']})" if meta.get("unit") else label


def bounds(f: dataclasses.Field) -> tuple[float | None, float | None, float | None]:
    """``(low, above, high)`` of a field declared with :func:`setting` (None where open)."""
    return f.metadata.get("low"), f.metadata.get("above"), f.metadata.get("high")


def _number(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def _rule(low, above, high, unit: str) -> str:
    u = f" {unit}" if unit else ""
    if low is not None and high is not None:
        return f"between {_number(low)} and {_number(high)}{u}"
    parts = []
    if above is not None:
        parts.append(f"more than {_number(above)}{u}")
    elif low is not None:
        parts.append(f"at least {_number(low)}{u}")
    if high is not None:
        parts.append(f"at most {_number(high)}{u}")
    return " and ".join(parts)


def validate(record: Any, kind: str = "setting") -> Any:
    """Check every field of a settings record against its declaration; return the record.

    A ``Literal`` field must hold one of its values, an ``int`` field an integer
    (not a bool), and a field declared with a range (:func:`setting`) a number
    within it; ``None`` passes where the type allows it. Fields are checked in
    declaration order and the first bad one is reported.

    Parameters
    ----------
    record : dataclass instance
    kind : str
        How the message names a field of this record ("detection setting").

    Raises
    ------
    WorkbenchError
        ``"<kind> '<field>' must be <rule>, got <value>"``.
    """
    cls = type(record)
    for f in dataclasses.fields(record):
        value = getattr(record, f.name)
        hint, optional = _without_none(_hints(cls)[f.name])
        if value is None and optional:
            continue

        def bad(rule: str) -> None:
            raise WorkbenchError(f"{kind} '{f.name}' must be {rule}, got {value!r}")

        if typing.get_origin(hint) is typing.Literal:
            allowed = typing.get_args(hint)
            if value not in allowed:
                bad(f"one of {', '.join(map(str, allowed))}")
            continue
        low, above, high = bounds(f)
        ranged = not (low is None and above is None and high is None)
        if hint is int and (isinstance(value, bool) or not isinstance(value, numbers.Integral)):
            bad("a non-negative integer" if low == 0 and high is None else "an integer")
        if not ranged:
            continue
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            bad("a number")
        if ((low is not None and not value >= low) or (above is not None and not value > above)
                or (high is not None and not value <= high)):
            if hint is int and low == 0 and high is None:
                bad("a non-negative integer")
            bad(_rule(low, above, high, f.metadata.get("unit", "")))
    return record
