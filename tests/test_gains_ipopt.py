"""The IPOPT gain design's soft-min gradient on far-from-normal follower loops.

A long sensing chain makes D_f L_ff so far from normal that its eigenvectors span
hundreds of orders of magnitude: the inverse of the eigenvector matrix overflows (its
∞ · 0 gave NaN gradients, which CasADi printed as "NaN detected for output grad_f_x") or
is singular in floating point although every eigenvalue is simple. Here a bidiagonal
"chain" (eigenvalues 1..k, coupling ``sub``) stands in for such a team.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest

import lapform
from lapform.gains import _ipopt


def chain(k: int, sub: float) -> np.ndarray:
    return np.diag(1.0 + np.arange(k)).astype(complex) + np.diag(np.full(k - 1, sub), -1)


def chain_laplacian(k: int, sub: float) -> np.ndarray:
    """A complex Laplacian (leaders 0, 1) whose follower block is ``chain(k, sub)``."""
    n = k + 2
    lap = np.zeros((n, n), dtype=complex)
    lap[2:, 2:] = chain(k, sub)
    lap[2:, 0] = lap[2:, 1] = -lap[2:, 2:].sum(axis=1) / 2
    return lap


def exact_gradient(k: int, tau: float) -> np.ndarray:
    """−∇ soft-min at d = 1: λ_j = d_j (1 + j), so ∂λ_j/∂d_i = δ_ij (1 + j)."""
    lam = 1.0 + np.arange(k)
    w = np.exp(-(lam - 1.0) / tau)
    w /= w.sum()
    return -np.concatenate([w * lam, np.zeros(k)])


def test_the_gradient_survives_an_overflowing_eigenvector_inverse():
    k, tau = 40, 0.1
    a = chain(k, 1e9)
    # the premise: the inverse of the eigenvector matrix gives a NaN gradient
    lam, right = np.linalg.eig(a)
    w = np.exp(-(lam.real - lam.real.min()) / tau)
    with np.errstate(all="ignore"):
        old = (np.linalg.inv(right).T * (a @ right)) @ (w / w.sum())
    assert not np.all(np.isfinite(old))

    soft = _ipopt._SoftMin(a, 10.0)
    soft.tau = tau
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        value, grad = soft(np.concatenate([np.ones(k), np.zeros(k)]) / 10.0)  # d = 1
    # IPOPT sees the objective in the tuned units (a power of two times the margin's)
    unit = soft.unit
    assert unit == 2.0 ** round(np.log2(unit))
    assert value / unit == pytest.approx(-1.0, abs=1e-4)
    # the variables are d / bound, so the gradient in them is bound times that in d
    np.testing.assert_allclose(grad / unit / 10.0, exact_gradient(k, tau), rtol=0, atol=1e-12)
    assert soft.unrepresentable == 0


def test_the_gradient_matches_finite_differences_on_a_random_team():
    rng = np.random.default_rng(1)
    edges = lapform.random_two_rooted(30, extra=30, seed=1)
    lap = lapform.design_weights(edges, rng.normal(size=30) + 1j * rng.normal(size=30))
    a = lap.dense()[2:, 2:]
    k = a.shape[0]
    d = rng.uniform(1, 10, k) * np.exp(2j * np.pi * rng.random(k))
    x = np.concatenate([d.real, d.imag]) / 10.0
    soft = _ipopt._SoftMin(a, 10.0)
    soft.tau = 0.02 * float(np.median(np.abs(np.linalg.eigvals(d[:, None] * a))))
    _, grad = soft(x)
    for _ in range(3):
        p = rng.normal(size=2 * k)
        p /= np.linalg.norm(p)
        soft._cache = (None, None)
        up = soft(x + 1e-6 * p)[0]
        soft._cache = (None, None)
        down = soft(x - 1e-6 * p)[0]
        assert grad @ p == pytest.approx((up - down) / 2e-6, rel=1e-5, abs=1e-9)


def test_ipopt_reaches_the_chains_best_margin():
    # with the overflowing inverse every run ended at once (Invalid_Number_Detected)
    k = 40
    starts = [np.ones(k, dtype=complex), np.full(k, 2.0 + 1j)]
    a = chain(k, 1e9)
    d = _ipopt.design(a, 10.0, starts, deadline=time.perf_counter() + 60).d
    margin = np.linalg.eigvals(d[:, None] * a).real.min()
    assert margin == pytest.approx(10.0, rel=1e-6)  # λ_1 = d_1 · 1 with |d_1| <= 10
    assert np.abs(d).max() <= 10.0 * (1 + 1e-9)


def test_an_unrepresentable_gradient_is_counted_not_printed(capfd):
    # sub = 1e9 over 50 robots: the vectors of the weighed eigenvalues no longer overlap
    # in floating point, so some gradients are NaN on purpose and end their IPOPT runs
    # the chain is acyclic, which design_gains solves in closed form block by block:
    # its one-block path is what runs IPOPT on a strongly connected block
    from lapform.gains._design import _design_block
    from lapform.gains._problem import DesignOptions
    from lapform.gains._region import Region

    a = chain_laplacian(50, 1e9)[2:, 2:]
    options = DesignOptions("nlp", 10.0, 0, None, 1, Region(), "ipopt", 5, "CLARABEL", 300.0)
    g = _design_block(a, np.arange(2, 52), (0, 1), options, None)
    err = capfd.readouterr().err
    assert "NaN detected" not in err
    assert any("not representable" in note for note in g.notes), g.notes
    assert "Invalid_Number_Detected" in g.stats.status
    assert g.stats.evaluations > 0
    assert g.margin > 0


@pytest.mark.parametrize(("c", "bound"), [(2.0**-20, 10.0), (2.0**7, 10.0), (1.0, 10.0 * 2.0**-5)])
def test_ipopt_sees_the_same_objective_in_any_units(c, bound):
    # IPOPT's variables are d / bound and its objective is brought to the measured units
    # by a power of two, so c·L (or another bound) shows it L's values and gradients at
    # bound 10, up to LAPACK's rounding; the true margin stays in the caller's units
    rng = np.random.default_rng(4)
    k = 12
    a = rng.normal(size=(k, k)) + 1j * rng.normal(size=(k, k))
    a = a * (rng.random((k, k)) < 0.4) + np.diag(rng.normal(size=k) + 1j * rng.normal(size=k))
    a = a / np.median(np.abs(np.diagonal(a)))  # |L_ii| about 1: the measured units
    tuned, other = _ipopt._SoftMin(a, 10.0), _ipopt._SoftMin(c * a, bound)
    assert tuned.unit == 1.0 and np.log2(other.unit) == round(np.log2(other.unit))
    x = 0.5 * np.concatenate([np.cos(np.arange(k)), np.sin(np.arange(k))])
    d = 10.0 * (x[:k] + 1j * x[k:])
    scale = float(np.median(np.abs(np.linalg.eigvals(d[:, None] * a))))
    tuned.tau, other.tau = 0.02 * scale, 0.02 * scale * c * bound / 10.0
    v0, g0 = tuned(x)
    v1, g1 = other(x)
    assert v1 == pytest.approx(v0, rel=1e-10)
    np.testing.assert_allclose(g1, g0, rtol=1e-9, atol=1e-12)
    assert other.best_margin == pytest.approx(c * bound / 10.0 * tuned.best_margin, rel=1e-10)
