"""Value checks of highway-env config dicts, shared by `jaxhighway.config`, the observation
and action option resolvers and the scenarios' validators: each raises a `ValueError`
naming the key, its value and what is allowed."""

import copy
import math
from typing import Any

import numpy as np

# Bounds that keep one env's arrays finite in size: the neighbour index packs slot ids in
# 16 bits; the frame loop is unrolled into a scan of this many frames per env step.
MAX_VEHICLES = 2**15 - 1
MAX_LANES = 256
MAX_FRAMES_PER_STEP = 1000


def _fail(where: str, key: str, value: Any, allowed: str):
    raise ValueError(f"{where}[{key!r}]={value!r} is not allowed; {allowed}")


def _is_int(v: Any) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool | np.bool_)


def _is_real(v: Any) -> bool:
    """A finite int or float (not a bool, not NaN or infinite)."""
    ok = isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)
    return ok and math.isfinite(float(v))


def _int(cfg: dict, key: str, lo: int, hi: int, where: str = "config") -> int:
    value = cfg[key]
    if not (_is_int(value) and lo <= value <= hi):
        _fail(where, key, value, f"it must be an int in [{lo}, {hi}]")
    return int(value)


def _real(cfg: dict, key: str, positive: bool = False, where: str = "config") -> float:
    value = cfg[key]
    if not (_is_real(value) and (not positive or value > 0)):
        _fail(where, key, value, f"it must be a finite number{' > 0' if positive else ''}")
    return float(value)


def _bool(cfg: dict, key: str, where: str = "config", none: bool = False) -> bool | None:
    """A bool (or the ints 0 and 1); strings such as "False" are refused, not truthy."""
    value = cfg[key]
    if none and value is None:
        return None
    if isinstance(value, bool | np.bool_) or (_is_int(value) and value in (0, 1)):
        return bool(value)
    return _fail(where, key, value, f"it must be True or False{' or None' if none else ''}")


def _pair(cfg: dict, key: str, where: str = "config", distinct: bool = True) -> list[float]:
    """Two finite numbers (different ones with `distinct`: a range [low, high])."""
    value = cfg[key]
    if (
        isinstance(value, str | bytes | dict)
        or not hasattr(value, "__len__")
        or len(value) != 2
        or not all(_is_real(v) for v in value)
        or (distinct and value[0] == value[1])
    ):
        what = "[low, high]: two different finite numbers" if distinct else "two finite numbers"
        _fail(where, key, value, f"it must be {what}")
    return [float(v) for v in value]


def _check_keys(given: dict, allowed: dict, where: str) -> None:
    unknown = sorted(set(given) - set(allowed), key=str)
    if unknown:
        raise ValueError(f"unknown {where} key(s) {unknown}; allowed keys: {sorted(allowed)}")


def _type_dict(value: Any, where: str, known: tuple[str, ...]) -> dict:
    """A copy of an observation/action config dict, checked to name a type."""
    if not isinstance(value, dict) or not isinstance(value.get("type"), str):
        raise ValueError(
            f"{where} must be a dict with a 'type' key (one of {list(known)}); got {value!r}"
        )
    return copy.deepcopy(dict(value))


def _unsupported(where: str, kind: str, known: tuple[str, ...], supported: str):
    if kind not in known:
        raise ValueError(f"unknown {where} type {kind!r}; highway-env's types: {list(known)}")
    raise NotImplementedError(f"{where} type {kind!r} is not supported yet; supported: {supported}")
