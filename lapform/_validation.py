"""Argument checks shared by the public functions and the scenario loader.

Every helper takes the value and the ``name`` the user knows it by (a keyword such as
``"seed"``, or a scenario key such as ``"gains.seed"``) and either returns the value in
its canonical type (a Python ``int``, ``float``, ``complex`` or a 1-D complex array) or
raises :class:`~lapform.exceptions.InputError` with a message that starts with ``name``,
says what was given and what to give instead. Nothing is coerced silently: ``0.7`` is not
an agent index, ``True`` is not a number, ``"4"`` is not a bound.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .exceptions import InputError

__all__: list[str] = []

#: Largest occupancy grid a map may have (cells). The planner keeps about
#: :data:`GRID_BYTES_PER_CELL` bytes per cell (occupancy, clearance, A* costs and parents).
MAX_GRID_CELLS = 10**8
#: Approximate memory the planner needs per grid cell (bytes).
GRID_BYTES_PER_CELL = 50

_INTEGERS = (int, np.integer)
_REALS = (int, float, np.integer, np.floating)


#: Largest team held as dense n x n arrays by default; above it matrices are sparse.
DENSE_SYSTEM_MAX = 5000


def sparse_for(sparse, n: int, name: str = "sparse") -> bool:
    """Whether to hold n x n matrices sparse: ``sparse`` when given (True/False), else
    by size (above :data:`DENSE_SYSTEM_MAX`)."""
    if sparse is None:
        return n > DENSE_SYSTEM_MAX
    return as_bool(sparse, name)


#: The largest coordinate or length (m) accepted where distances are squared (barriers,
#: spacing) or summed over a team: its square, times a team's worth of terms, stays finite.
LARGEST_LENGTH = 1e150


def down_text(value: float, digits: int = 4) -> str:
    """``value`` rounded down to ``digits`` significant digits, as text: a limit that
    still holds when a message quotes it."""
    if not (math.isfinite(value) and value > 0):
        return f"{value:g}"
    scale = 10.0 ** (math.floor(math.log10(value)) - digits + 1)
    out = math.floor(value / scale) * scale
    return f"{out:.{digits}g}"


#: Largest text file lapform reads (scenarios, robots, maps, controllers, certificates).
MAX_TEXT_BYTES = 256 * 2**20


def read_text(path, what: str, *, missing: str = "", max_bytes: int = MAX_TEXT_BYTES) -> str:
    """A UTF-8 file's text (a leading byte-order mark dropped); InputError naming the
    file (and ``what`` it should be) when it is missing, a folder, not a regular file (a
    FIFO or a device would block or never end), larger than ``max_bytes``, not UTF-8 or
    unreadable. ``missing`` adds a hint to the no-such-file message."""
    import stat
    from pathlib import Path

    try:
        mode = Path(path).stat().st_mode
        if stat.S_ISDIR(mode):
            raise IsADirectoryError
        if not stat.S_ISREG(mode):
            raise InputError(f"{path}: not a regular file, so not a {what}")
        with open(path, "rb") as fh:
            data = fh.read(max_bytes + 1)
        if len(data) > max_bytes:
            raise InputError(
                f"{path}: larger than {_format_bytes(max_bytes)}, too large for a {what}"
            )
        return data.decode("utf-8").removeprefix("\ufeff")
    except FileNotFoundError:
        hint = f" ({missing})" if missing else ""
        raise InputError(f"{path}: no such {what}{hint}") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a folder, not a {what}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a {what} (not UTF-8 text)") from None
    except OSError as err:
        raise InputError(f"{path}: cannot read it ({err.strerror or err})") from None


def unique_keys(pairs: list) -> dict:
    """``json.loads``' ``object_pairs_hook``: an object whose keys all differ. A repeated
    key is ambiguous (``json`` keeps the last value, other readers the first), so a value
    appended to an edited file would pass unseen; InputError naming the key."""
    out = dict(pairs)
    if len(out) != len(pairs):
        seen: set = set()
        key = next(k for k, _ in pairs if k in seen or seen.add(k))
        raise InputError(f"the key {key!r} appears twice in one object")
    return out


def as_angles(values, n: int, name: str = "headings") -> np.ndarray:
    """``n`` finite real angles (rad), one per robot, as a float array.

    Complex values, values that are not numbers (strings, ragged lists, mappings), the
    wrong count and non-finite entries are refused, each with its own message that
    starts with ``name``.
    """
    try:
        raw = np.asarray(values)
    except (TypeError, ValueError):  # ragged nested lists
        raise InputError(f"{name} must be {n} angles in radians, got {_given(values)}") from None
    if np.iscomplexobj(raw):
        raise InputError(f"{name} must be real angles (rad), got complex values")
    try:
        th = raw.astype(float)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be {n} angles in radians, got {raw.dtype}") from None
    if th.shape != (n,):
        raise InputError(f"{name}: expected {n} angles (rad), one per robot, got shape {th.shape}")
    if not np.all(np.isfinite(th)):
        bad = int(np.flatnonzero(~np.isfinite(th))[0])
        raise InputError(f"{name} must be finite; robot {bad}'s is {th[bad]}")
    return th


def _is_bool(value) -> bool:
    return isinstance(value, (bool, np.bool_))


def as_bool(value, name: str) -> bool:
    """``value`` as a bool; only ``True``/``False`` (or numpy's) are accepted."""
    if not _is_bool(value):
        raise InputError(f"{name} must be True or False, got {_given(value)}")
    return bool(value)


def _given(value) -> str:
    """``value`` as the message shows it: its repr and, when that is ambiguous, its type;
    an array by its shape and dtype."""
    if isinstance(value, np.ndarray) and value.ndim > 0:
        return f"a {' x '.join(map(str, value.shape))} array of {value.dtype}"
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    if _is_bool(value) or isinstance(value, (str, bytes)):
        return f"{text} (a {type(value).__name__})"
    return text


def as_int(value, name: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """An integer in ``[minimum, maximum]``, as a Python ``int``.

    Parameters
    ----------
    value : int or numpy integer
        Booleans and floats (even ``3.0``) are rejected: an integer key must be written
        as an integer.
    name : str
        What the value is called, for the message.
    minimum, maximum : int, optional
        Inclusive bounds.

    Returns
    -------
    int

    Raises
    ------
    InputError
        A non-integer or a value outside the bounds.

    Examples
    --------
    >>> as_int(3, "starts", minimum=0)
    3
    >>> as_int(-1, "seed", minimum=0)
    Traceback (most recent call last):
    ...
    lapform.exceptions.InputError: seed must be >= 0, got -1
    """
    if _is_bool(value) or not isinstance(value, _INTEGERS):
        hint = ""
        if isinstance(value, (float, np.floating)) and float(value).is_integer():
            if abs(value) < 1e15:
                hint = f"; write {int(value)} without the decimal point"
        raise InputError(f"{name} must be an integer, got {_given(value)}{hint}")
    out = int(value)
    if minimum is not None and out < minimum:
        raise InputError(f"{name} must be >= {minimum}, got {out}")
    if maximum is not None and out > maximum:
        raise InputError(f"{name} must be <= {maximum}, got {out}")
    return out


def as_float(
    value,
    name: str,
    *,
    positive: bool = False,
    minimum: float | None = None,
    maximum: float | None = None,
    finite: bool = True,
) -> float:
    """A real number, as a Python ``float``.

    Parameters
    ----------
    value : int, float or numpy real
        Booleans, strings and complex numbers are rejected.
    name : str
        What the value is called, for the message.
    positive : bool
        Require ``value > 0``.
    minimum, maximum : float, optional
        Inclusive bounds.
    finite : bool
        Reject NaN and infinities (default). With ``False`` only NaN is rejected.

    Returns
    -------
    float

    Raises
    ------
    InputError
        A non-number, a non-finite value or a value outside the bounds.

    Examples
    --------
    >>> as_float(4, "bound", positive=True)
    4.0
    >>> as_float("4", "bound", positive=True)
    Traceback (most recent call last):
    ...
    lapform.exceptions.InputError: bound must be a number, got '4' (a str)
    """
    if _is_bool(value) or not isinstance(value, _REALS):
        raise InputError(f"{name} must be a number, got {_given(value)}")
    out = _real(value)
    if math.isnan(out) or (finite and math.isinf(out)):
        raise InputError(f"{name} must be a finite number, got {out}")
    if positive and not out > 0:
        raise InputError(f"{name} must be a positive number, got {out:g}")
    if minimum is not None and out < minimum:
        raise InputError(f"{name} must be >= {minimum:g}, got {out:g}")
    if maximum is not None and out > maximum:
        raise InputError(f"{name} must be <= {maximum:g}, got {out:g}")
    return out


def as_within(
    value, name: str, low: float, high: float, unit: str = "", *, zero: bool = False, hint: str = ""
) -> float:
    """A number in [low, high] (``zero``: or exactly 0), as a float; InputError naming the
    range (in ``unit``), with ``hint`` appended, otherwise. Below a positive ``low`` the
    number must first be positive (unless ``zero``), and never negative."""
    positive = low > 0 and not zero
    out = as_float(value, name, positive=positive, minimum=None if positive else 0.0)
    if not (low <= out <= high or (zero and out == 0)):
        u = f" {unit}" if unit else ""
        raise InputError(f"{name} = {out:g}{u} is outside {low:g} to {high:g}{u}{hint}")
    return out


def as_box(value, name: str = "arena", *, reach: float = LARGEST_LENGTH) -> tuple:
    """(x_min, y_min, x_max, y_max): four finite numbers within ±``reach``, the maxima
    above the minima, as floats; InputError naming ``name`` otherwise (text and
    mappings included: they are not four numbers)."""
    form = f"{name} must be [x_min, y_min, x_max, y_max] in metres"
    if isinstance(value, (str, bytes, dict)):
        raise InputError(f"{form}, got {_given(value)}")
    try:
        items = list(value)
    except TypeError:
        raise InputError(f"{form}, got {_given(value)}") from None
    if len(items) != 4:
        raise InputError(f"{form}, got {len(items)} numbers")
    box = tuple(as_float(v, name, minimum=-reach, maximum=reach) for v in items)
    if box[2] <= box[0] or box[3] <= box[1]:
        raise InputError(f"{form}, with x_max > x_min and y_max > y_min; got {list(box)}")
    return box


def as_choice(value, name: str, choices: Sequence[str]) -> str:
    """One of ``choices`` (strings).

    Raises
    ------
    InputError
        Anything else; the message lists the choices.
    """
    if not isinstance(value, str) or value not in choices:
        raise InputError(f"{name} must be one of {', '.join(choices)}; got {_given(value)}")
    return value


def _real(value) -> float:
    """``float(value)``, with integers beyond the float range as infinities."""
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def _parse_complex(value, what: str) -> complex:
    """A planar point: a number, a string such as ``"1-2j"`` or an ``[x, y]`` pair.

    Non-finite values pass (callers that need finiteness use :func:`as_point`).
    """
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if isinstance(value, str):
        try:
            return complex(value.replace(" ", "").replace("i", "j"))
        except ValueError:
            raise InputError(
                f"{what}: cannot read {value!r} as a complex number; write it as "
                f"'1-2j' or as an [x, y] pair"
            ) from None
    if _is_bool(value):
        raise InputError(
            f"{what}: {value!r} is a boolean, not a planar point; give a complex number, "
            f"an [x, y] pair or a string such as '1-2j'"
        )
    if isinstance(value, (int, float, complex, np.number)):
        return complex(_real(value.real), _real(value.imag))
    if isinstance(value, (Sequence, np.ndarray)) and not isinstance(value, bytes):
        if len(value) == 2 and all(isinstance(v, _REALS) and not _is_bool(v) for v in value):
            return complex(_real(value[0]), _real(value[1]))
        raise InputError(
            f"{what}: cannot read {_given(value)} as a planar point; an [x, y] pair holds "
            f"two real numbers"
        )
    raise InputError(
        f"{what}: cannot read {_given(value)} as a planar point; give a complex number, "
        f"an [x, y] pair or a string such as '1-2j'"
    )


def as_point(value, name: str) -> complex:
    """A finite planar point from a number, a string such as ``"1-2j"`` or ``[x, y]``.

    Raises
    ------
    InputError
        Anything else, a boolean, or a non-finite coordinate.

    Examples
    --------
    >>> as_point([3, -1], "start"), as_point("2+1j", "goal")
    ((3-1j), (2+1j))
    """
    z = _parse_complex(value, name)
    if not (math.isfinite(z.real) and math.isfinite(z.imag)):
        raise InputError(f"{name}: {z} is not finite; a point needs finite coordinates")
    return z


def as_complex_vector(
    values,
    what: str = "points",
    *,
    length: int | None = None,
    noun: str = "points",
    largest: float | None = None,
) -> np.ndarray:
    """Planar points (or other complex values, named by ``noun``) as a 1-D complex array.

    Accepts complex numbers, an ``(n, 2)`` real array of ``[x, y]`` pairs, a real 1-D
    array (points on the real axis), or a list mixing numbers, pairs and strings such
    as ``"1-2j"``. Booleans and non-finite values are rejected, and with ``largest``
    (for example :data:`LARGEST_LENGTH`) coordinates beyond ±largest.
    """
    if isinstance(values, np.ma.MaskedArray) and np.ma.is_masked(values):
        raise InputError(
            f"{what}: a masked array with masked entries; give every value (fill or drop "
            "the masked ones first)"
        )
    if isinstance(values, (bytes, bytearray, memoryview, dict, set, frozenset)):
        kind = "an unordered set" if isinstance(values, (set, frozenset)) else "a mapping"
        if isinstance(values, (bytes, bytearray, memoryview)):
            kind = "bytes"
        raise InputError(
            f"{what}: expected a sequence of planar points (complex numbers or [x, y] "
            f"pairs, in robot order), got {kind}"
        )
    if isinstance(values, np.ndarray) and values.dtype != object:
        arr = np.asarray(values)
        if arr.dtype == bool or not np.issubdtype(arr.dtype, np.number):
            raise InputError(f"{what}: expected numbers, got dtype {arr.dtype}")
        if arr.ndim == 2 and arr.shape[1] == 2 and not np.iscomplexobj(arr):
            # set the parts directly: 1j * inf would make a NaN real part
            out = np.empty(arr.shape[0], dtype=complex)
            out.real, out.imag = arr[:, 0], arr[:, 1]
        elif arr.ndim == 1:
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
            [_parse_complex(v, f"{what}: entry {k}") for k, v in enumerate(values)], dtype=complex
        )
    out = np.ascontiguousarray(out, dtype=complex)
    bad = np.flatnonzero(~np.isfinite(out))
    if bad.size:
        raise InputError(
            f"{what}: entry {int(bad[0])} is {out[bad[0]]}, not finite; all {noun} must be finite"
        )
    if length is not None and out.shape[0] != length:
        raise InputError(f"{what}: expected {length} {noun} (one per agent), got {out.shape[0]}")
    if largest is not None:
        big = np.flatnonzero(np.maximum(np.abs(out.real), np.abs(out.imag)) > largest)
        if big.size:
            raise InputError(
                f"{what}: entry {int(big[0])} is {out[big[0]]:.3g}, beyond ±{largest:g}: "
                f"distances between such {noun} overflow when squared; give them in metres"
            )
    return out


def as_leaders(leaders, n: int, name: str = "leaders") -> tuple[int, int]:
    """Two distinct agent indices in ``range(n)``.

    Raises
    ------
    InputError
        Not a pair, an entry that is not an integer (floats and booleans included), an
        agent that does not exist, or the same agent twice.

    Examples
    --------
    >>> as_leaders([0, 2], 4)
    (0, 2)
    """
    if isinstance(leaders, (str, bytes)) or not isinstance(leaders, (Sequence, np.ndarray)):
        raise InputError(
            f"{name}: expected two agent indices such as [0, 1], got {_given(leaders)}"
        )
    if len(leaders) != 2:
        raise InputError(
            f"{name}: expected exactly two agent indices such as [0, 1], got {len(leaders)}"
        )
    pair = []
    for v in leaders:
        if _is_bool(v) or not isinstance(v, _INTEGERS):
            raise InputError(
                f"{name}: expected two agent indices (integers 0..{n - 1}) such as [0, 1], "
                f"got {_given(list(leaders))}"
            )
        v = int(v)
        if not 0 <= v < n:
            raise InputError(f"{name}: agent {v} does not exist (agents are 0..{n - 1})")
        pair.append(v)
    if pair[0] == pair[1]:
        raise InputError(f"{name}: the two leaders must differ, got {pair[0]} twice")
    return pair[0], pair[1]


def _format_bytes(count: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if count < 1024 or unit == "EiB":
            return f"{count:.3g} {unit}"
        count /= 1024
    raise AssertionError  # pragma: no cover


def _grid_cells(width: float, height: float, resolution: float) -> float:
    # as GridMap.from_shapes: ceil(size / resolution) cells along each side, at least
    # one; in floats (an overflowing count is inf, never an int too large for a float)
    with np.errstate(over="ignore"):
        cols, rows = np.float64(width) / resolution, np.float64(height) / resolution
        return float(max(1.0, np.ceil(cols)) * max(1.0, np.ceil(rows)))


def check_grid_size(width: float, height: float, resolution: float, name: str) -> None:
    """Refuse a map whose grid would exceed :data:`MAX_GRID_CELLS` cells.

    Parameters
    ----------
    width, height, resolution : float
        Map size and cell size in metres (positive and finite).
    name : str
        What the map is called, for the message.

    Raises
    ------
    InputError
        The grid is too large; the message gives its cell count, the memory it would
        need and the finest resolution (three significant digits) that fits.

    Examples
    --------
    >>> check_grid_size(80, 50, 0.25, "map")  # 320 x 200 cells
    """
    cells = _grid_cells(width, height, resolution)
    if cells <= MAX_GRID_CELLS:
        return
    fits = math.sqrt(width * height / MAX_GRID_CELLS)
    while True:
        # round up to three significant digits, then step up until the grid fits
        step = 10.0 ** (math.floor(math.log10(fits)) - 2)
        fits = math.ceil(fits / step) * step
        if _grid_cells(width, height, fits) <= MAX_GRID_CELLS:
            break
        fits *= 1.01
    raise InputError(
        f"{name}: a {width:g} m x {height:g} m map at resolution {resolution:g} m has "
        f"{cells:.3g} grid cells, which would need about "
        f"{_format_bytes(cells * GRID_BYTES_PER_CELL)} of memory; the limit is "
        f"{MAX_GRID_CELLS:.0e} cells: use a resolution of at least {fits:.3g} m or a "
        f"smaller map"
    )


def followers_of(n: int, leaders: tuple[int, int]) -> np.ndarray:
    """The follower indices, in increasing order."""
    mask = np.ones(n, dtype=bool)
    mask[list(leaders)] = False
    return np.flatnonzero(mask)


#: Largest |row sum| of a Laplacian, relative to max(1, its largest off-diagonal |entry|).
ROW_SUM_TOL = 1e-9


def check_row_sums(mat, name: str = "L") -> None:
    """Raise InputError unless every row of the Laplacian ``mat`` (a dense array or a
    scipy.sparse matrix) sums to zero within ROW_SUM_TOL: ``name``·1 = 0."""
    if hasattr(mat, "tocsr"):  # scipy.sparse, without importing it here
        mat = mat.tocoo()
        sums = np.asarray(mat.sum(axis=1)).ravel()
        diag = mat.diagonal()
        off = np.abs(mat.data[mat.row != mat.col])
    else:
        sums = mat.sum(axis=1)
        diag = np.diagonal(mat)
        off = np.abs(mat)
        np.fill_diagonal(off, 0.0)
    largest = float(off.max()) if off.size else 0.0
    if sums.size and np.abs(sums).max() > ROW_SUM_TOL * max(1.0, largest):
        i = int(np.argmax(np.abs(sums)))
        raise InputError(
            f"row {i} of {name} does not sum to zero: the diagonal is {diag[i]:.6g} but "
            f"the off-diagonal weights sum to {diag[i] - sums[i]:.6g}, so {name}·1 ≠ 0 "
            f"and {name} is not a Laplacian; set {name}[{i},{i}] to minus the sum of the "
            f"row's off-diagonal entries"
        )


def row_nonzero(mat, r: int) -> bool:
    """Whether row ``r`` of a dense array or a scipy.sparse matrix has a nonzero entry."""
    if hasattr(mat, "tocsr"):  # scipy.sparse, without importing it here
        mat = mat.tocsr()
        return bool(np.any(mat.data[mat.indptr[r] : mat.indptr[r + 1]] != 0))
    return bool(np.any(mat[r] != 0))
