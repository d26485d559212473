"""Formation shapes: input forms, validation, similarity fit (the formation error)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from lapform import Formation, InputError, InvalidFormationError

finite = st.floats(-10, 10, allow_nan=False)
cplx = st.builds(complex, finite, finite)


def test_input_forms_agree():
    ref = np.array([0, 4, -1 - 5j])
    for form in ([0, 4, -1 - 5j], [[0, 0], [4, 0], [-1, -5]], ["0", "4", "-1-5j"], ref):
        np.testing.assert_array_equal(Formation(form).points, ref)


def test_points_are_read_only():
    f = Formation([0, 1, 1j])
    with pytest.raises(ValueError):
        f.points[0] = 5


@pytest.mark.parametrize(
    "points,match",
    [
        ([0, 1, np.nan], "not finite"),
        ([0, 1, complex(np.inf, 0)], "not finite"),
        ([0, 1 + 1j, 3, 1 + 1j], "points 1 and 3 coincide"),
        ([0], "at least two"),
        (["0", "one"], "cannot read"),
    ],
)
def test_bad_shapes(points, match):
    with pytest.raises(InvalidFormationError, match=match):
        Formation(points)


def test_coinciding_points_named_for_large_shapes():
    pts = np.arange(500, dtype=complex)
    pts[417] = pts[12]
    with pytest.raises(InvalidFormationError, match="points 12 and 417 coincide"):
        Formation(pts)


def test_fit_recovers_similarity():
    f = Formation([0, 4, -1, -1 - 5j, -5 - 7j, 3 - 8j])
    c1, c2 = 2 - 1j, 0.5 * np.exp(0.3j)
    fit = f.fit(f.similar(c1, c2))
    assert fit.residual < 1e-12
    assert abs(fit.c1 - c1) < 1e-12 and abs(fit.c2 - c2) < 1e-12
    assert fit.scale == pytest.approx(0.5) and fit.rotation == pytest.approx(0.3)


def test_place_puts_leaders_where_asked():
    f = Formation([0, 4, -1, -1 - 5j])
    p = f.place([1 + 1j, 3 + 2j], leaders=(0, 1))
    assert p[0] == pytest.approx(1 + 1j) and p[1] == pytest.approx(3 + 2j)
    assert f.fit(p).residual < 1e-12
    with pytest.raises(InputError, match="same point"):
        f.place([1, 1])


@given(st.lists(cplx, min_size=3, max_size=12, unique=True), st.integers(0, 2**32 - 1))
def test_fit_is_the_least_squares_solution(points, seed):
    pts = np.array(points)
    if np.min(np.abs(pts[:, None] - pts[None, :]) + np.eye(len(pts)) * 99) < 1e-3:
        return
    f = Formation(pts)
    rng = np.random.default_rng(seed)
    p = rng.normal(size=pts.size) + 1j * rng.normal(size=pts.size)
    fit = f.fit(p)
    basis = np.column_stack([np.ones_like(pts), pts])
    coef, *_ = np.linalg.lstsq(basis, p, rcond=None)
    assert abs(fit.c1 - coef[0]) < 1e-8 and abs(fit.c2 - coef[1]) < 1e-8
    assert fit.residual == pytest.approx(np.linalg.norm(p - basis @ coef), abs=1e-9)
    # similarity-invariance of the residual of the shape itself
    assert f.fit(f.similar(coef[0], coef[1])).residual < 1e-9 * (1 + abs(coef[1]) * 20)


def test_fit_vectorises_over_a_trajectory():
    f = Formation([0, 1, 1j, 1 + 1j])
    rng = np.random.default_rng(0)
    traj = rng.normal(size=(7, 4)) + 1j * rng.normal(size=(7, 4))
    fits = f.fit(traj)
    assert fits.residual.shape == (7,)
    for k in range(7):
        one = f.fit(traj[k])
        assert one.residual == pytest.approx(fits.residual[k])
        assert one.c2 == pytest.approx(fits.c2[k])


def test_fit_rejects_wrong_length():
    with pytest.raises(InputError, match="expected 3 agents"):
        Formation([0, 1, 1j]).fit([0, 1])


def test_to_dict_round_trip():
    f = Formation([0, 1 + 2j, -3j])
    assert Formation(f.to_dict()["points"]).points.tolist() == f.points.tolist()
