"""Shared validators: shape, dtype and finiteness checks that name the argument (STYLE.md habit 6)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pipeline.core.errors import InputError


def as_array(
    value: object,
    name: str,
    *,
    shape: Sequence[int | None] | None = None,
    dtype: type | np.dtype = np.float64,
    finite: bool = True,
) -> np.ndarray:
    """Convert ``value`` to an array and check it.

    Parameters
    ----------
    value : array-like to convert.
    name : argument name used in the error message.
    shape : expected shape; ``None`` entries match any length, a leading ``...`` is not supported
        (use :func:`check_trailing_shape` for batched inputs).
    dtype : dtype to convert to.
    finite : reject NaN and infinities.

    Raises
    ------
    InputError naming ``name`` when the value has the wrong shape or non-finite entries.
    """
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise InputError(f"cannot convert to {np.dtype(dtype).name} array ({exc})", field=name) from None
    if shape is not None:
        check_shape(arr, name, shape)
    if finite and arr.dtype.kind in "fc" and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InputError(f"non-finite value at index {tuple(int(i) for i in bad)}", field=name)
    return arr


def check_shape(arr: np.ndarray, name: str, shape: Sequence[int | None]) -> None:
    """Raise :class:`InputError` unless ``arr.shape`` matches ``shape`` (``None`` = any)."""
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"expected shape {want}, got {arr.shape}", field=name)


def check_trailing_shape(arr: np.ndarray, name: str, trailing: Sequence[int]) -> None:
    """Raise :class:`InputError` unless the last dimensions of ``arr`` equal ``trailing``."""
    k = len(trailing)
    if arr.ndim < k or tuple(arr.shape[arr.ndim - k :]) != tuple(trailing):
        want = "(..., " + ", ".join(str(s) for s in trailing) + ")"
        raise InputError(f"expected shape {want}, got {arr.shape}", field=name)


def check_range(value: float, name: str, low: float, high: float) -> float:
    """Raise :class:`InputError` unless ``low <= value <= high``; return ``value``."""
    if not (np.isfinite(value) and low <= value <= high):
        raise InputError(f"{value!r} is outside the allowed range [{low}, {high}]", field=name)
    return value


def as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    """The house ``rng`` parameter: a Generator, a seed, or ``None`` for fresh entropy."""
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(rng)
