"""Library code never swaps the process-wide warnings state (catch_warnings is not thread-safe).

Campaign cases run on Dask worker threads; a ``warnings.catch_warnings()`` there would swap
the filters of every thread of the process. The library avoids its warnings at their
source instead: the SDP steps unpack cvxpy's solution without its inaccuracy warning, the
sampled-loop certificate solves its Stein equation without scipy's ill-conditioning
warning, and a campaign case only turns off numpy's floating-point warnings (per thread).
"""

from __future__ import annotations

import sys
import warnings

import numpy as np
import pytest
import scipy.linalg

import lapform
from lapform._certify import _stein


@pytest.fixture
def lapform_swaps(monkeypatch) -> list[str]:
    """The lapform modules that enter ``warnings.catch_warnings`` while the test runs."""
    callers: list[str] = []
    real = warnings.catch_warnings

    def spy(*args, **kwargs):
        caller = sys._getframe(1).f_globals.get("__name__", "")
        if caller.startswith("lapform"):
            callers.append(caller)
        return real(*args, **kwargs)

    monkeypatch.setattr(warnings, "catch_warnings", spy)
    return callers


def inaccurate_team():
    """A 16-robot team whose Hermitian-part SDP ends OPTIMAL_INACCURATE in Clarabel."""
    rng = np.random.default_rng(3)
    edges = lapform.random_two_rooted(16, extra=16, seed=3)
    return lapform.design_weights(edges, rng.normal(size=16) + 1j * rng.normal(size=16))


def test_the_sdp_design_neither_warns_nor_swaps_filters(lapform_swaps):
    lap = inaccurate_team()
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        g = lapform.design_gains(lap, method="sdp", bound=10)
    # the premise: a solve was inaccurate, which cvxpy's Problem.solve warns about
    assert any("inaccurate" in note for note in g.notes)
    assert [str(w.message) for w in seen] == []
    assert lapform_swaps == []
    assert g.margin > 0


def test_the_sampled_certificate_does_not_swap_filters(lapform_swaps):
    cert = lapform.certify(lapform.design("paper-six"), exact=True, sample_period=0.02)
    assert cert.exact_ok
    assert lapform_swaps == []


def test_a_campaign_case_does_not_swap_filters(lapform_swaps):
    spec = lapform.CampaignSpec.from_dict({"campaign": {"n": [6], "seeds": 1}})
    row = spec.run_case(spec.cases()[0].id)
    assert row["ok"], row
    assert lapform_swaps == []


@pytest.mark.parametrize("k", [1, 4, 9, 10, 30])
def test_the_stein_solve_matches_scipy(k):
    rng = np.random.default_rng(k)
    m = rng.normal(size=(k, k)) + 1j * rng.normal(size=(k, k))
    a = m / (1.05 * np.abs(np.linalg.eigvals(m)).max())  # spectral radius < 1
    x = _stein(a)
    np.testing.assert_allclose(a.conj().T @ x @ a - x, -np.eye(k), atol=1e-12)
    ref = scipy.linalg.solve_discrete_lyapunov(a.conj().T, np.eye(k))
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_an_ill_conditioned_stein_equation_does_not_warn():
    # scipy's solve_discrete_lyapunov warns (LinAlgWarning) on this one
    a = np.array([[0.5, 1e9], [0.0, 0.5]], dtype=complex)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        x = _stein(a)
        assert np.all(np.isfinite(x))
