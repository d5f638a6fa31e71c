"""Range checks for config values: one message format for every config.

Each check names the key as a user writes it on the command line (``algo.nstep``), the
allowed range and the value given, and raises ``ValueError`` before any work is done.
"""

from __future__ import annotations

import math
from collections.abc import Iterable


def check_int(key: str, value, lo: int | None = None, hi: int | None = None) -> int:
    """``value`` must be an ``int`` (not a bool, not a float such as 30.0) in ``[lo, hi]``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{key} must be an integer{_range(lo, hi)}, got {value!r} "
                         f"({type(value).__name__})")  # fmt: skip
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ValueError(f"{key} must be an integer{_range(lo, hi)}, got {value!r}")
    return value


def check_float(key: str, value, lo: float | None = None, hi: float | None = None, *,
                lo_open: bool = False, hi_open: bool = False, allow_inf: bool = False) -> float:  # fmt: skip
    """``value`` must be a real number (not NaN; inf only with ``allow_inf``) in the
    interval from ``lo`` to ``hi`` (open at an end where ``lo_open`` / ``hi_open``)."""
    what = (
        f"{key} must be a {'' if allow_inf else 'finite '}number{_range(lo, hi, lo_open, hi_open)}"
    )
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{what}, got {value!r} ({type(value).__name__})")
    v = float(value)
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ValueError(f"{what}, got {value!r}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ValueError(f"{what}, got {value!r}")
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise ValueError(f"{what}, got {value!r}")
    return v


def check_choice(key: str, value, choices: Iterable) -> object:
    """``value`` must be one of ``choices``."""
    choices = tuple(choices)
    if value not in choices:
        raise ValueError(f"{key} must be one of {', '.join(map(repr, choices))}; got {value!r}")
    return value


def _num(x) -> str:
    """An int as itself (a seed bound of 4294967294, not 4.29497e+09), a float by ``g``."""
    return str(x) if isinstance(x, int) else f"{x:g}"


def _range(lo, hi, lo_open=False, hi_open=False) -> str:
    if lo is None and hi is None:
        return ""
    if hi is None:
        return f" {'>' if lo_open else '>='} {_num(lo)}"
    if lo is None:
        return f" {'<' if hi_open else '<='} {_num(hi)}"
    return f" in {'(' if lo_open else '['}{_num(lo)}, {_num(hi)}{')' if hi_open else ']'}"


def choice_enum(name: str, values: Iterable[str]) -> type:
    """A ``str`` Enum of ``values`` for a config field: OmegaConf then checks an override
    and names the choices in its error (``env.backend=nativ``: "expected one of [bullet,
    native]"); each member equals, hashes, prints and formats as its string, so code that
    compares with ``"native"`` or uses it as a key is unchanged."""
    from enum import Enum

    def _str(self):
        return str.__str__(self)

    def _format(self, spec):
        return str.__format__(str.__str__(self), spec)

    cls = Enum(name, {v: v for v in values}, type=str)
    cls.__str__, cls.__format__ = _str, _format
    return cls
