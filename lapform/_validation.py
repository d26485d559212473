"""Conversions shared by the public functions: planar points, indices, finiteness."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .exceptions import InputError

__all__: list[str] = []


def _parse_complex(value, what: str) -> complex:
    if isinstance(value, str):
        try:
            return complex(value.replace(" ", "").replace("i", "j"))
        except ValueError:
            raise InputError(
                f"{what}: cannot read {value!r} as a complex number; write it as "
                f"'1-2j' or as an [x, y] pair"
            ) from None
    if isinstance(value, Sequence) and len(value) == 2:
        x, y = value
        return complex(float(x), float(y))
    try:
        return complex(value)
    except (TypeError, ValueError):
        raise InputError(
            f"{what}: cannot read {value!r} as a planar point; give a complex number, "
            f"an [x, y] pair or a string such as '1-2j'"
        ) from None


def as_complex_vector(values, what: str = "points", *, length: int | None = None) -> np.ndarray:
    """Planar points as a 1-D complex array.

    Accepts complex numbers, an ``(n, 2)`` real array of ``[x, y]`` pairs, a real 1-D
    array (points on the real axis), or a list mixing numbers, pairs and strings such
    as ``"1-2j"``. Non-finite values are rejected.
    """
    if isinstance(values, np.ndarray) and values.dtype != object:
        arr = values
        if arr.ndim == 2 and arr.shape[1] == 2 and not np.iscomplexobj(arr):
            out = arr[:, 0].astype(float) + 1j * arr[:, 1].astype(float)
        elif arr.ndim == 1:
            if not np.issubdtype(arr.dtype, np.number):
                raise InputError(f"{what}: expected numbers, got dtype {arr.dtype}")
            out = arr.astype(complex)
        else:
            raise InputError(
                f"{what}: expected a 1-D complex array or an (n, 2) array of [x, y] "
                f"pairs, got shape {arr.shape}"
            )
    else:
        if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
            try:
                values = list(values)
            except TypeError:
                raise InputError(
                    f"{what}: expected a sequence of planar points, got {type(values).__name__}"
                ) from None
        out = np.array(
            [_parse_complex(v, f"{what}[{k}]") for k, v in enumerate(values)], dtype=complex
        )
    out = np.ascontiguousarray(out, dtype=complex)
    bad = np.flatnonzero(~np.isfinite(out))
    if bad.size:
        raise InputError(
            f"{what}: entry {int(bad[0])} is {out[bad[0]]}, not finite; every point needs "
            f"finite coordinates"
        )
    if length is not None and out.shape[0] != length:
        raise InputError(f"{what}: expected {length} points (one per agent), got {out.shape[0]}")
    return out


def as_leaders(leaders, n: int) -> tuple[int, int]:
    """Two distinct agent indices in ``range(n)``."""
    try:
        pair = tuple(int(v) for v in leaders)
    except (TypeError, ValueError):
        raise InputError(f"leaders: expected two agent indices, got {leaders!r}") from None
    if len(pair) != 2:
        raise InputError(f"leaders: expected exactly two agent indices, got {len(pair)}")
    for v in pair:
        if not 0 <= v < n:
            raise InputError(f"leaders: agent {v} does not exist (agents are 0..{n - 1})")
    if pair[0] == pair[1]:
        raise InputError(f"leaders: the two leaders must differ, got {pair[0]} twice")
    return pair


def followers_of(n: int, leaders: tuple[int, int]) -> np.ndarray:
    """The follower indices, in increasing order."""
    mask = np.ones(n, dtype=bool)
    mask[list(leaders)] = False
    return np.flatnonzero(mask)
