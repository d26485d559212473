"""The large-block constructions: Ballantine by halves, the chunk budget, fragile margins."""

from __future__ import annotations

import time

import numpy as np
import pytest

import lapform
from lapform.gains import _ballantine, _design, _nlp
from lapform.graph import strong_blocks

BOUND = 10.0


def _block(n: int, seed: int) -> np.ndarray:
    """The largest strongly connected follower block of a seeded random team."""
    rng = np.random.default_rng([seed, n])
    edges = lapform.random_two_rooted(n, extra=n, seed=rng)
    shape = rng.standard_normal(n) + 1j * rng.standard_normal(n)
    a, _, _ = lapform.follower_block(lapform.design_weights(edges, shape, leaders=(0, 1)))
    _, _, blocks = strong_blocks(a)
    big = max(blocks, key=len)
    return a[np.ix_(big, big)]


def _with_leaders(block: np.ndarray) -> np.ndarray:
    """A Laplacian whose follower block is ``block``: two leaders (rows zero) ahead of it,
    the first heard by every follower so that each row sums to zero."""
    k = block.shape[0]
    lap = np.zeros((k + 2, k + 2), dtype=complex)
    lap[2:, 2:] = block
    lap[2:, 0] = -block.sum(axis=1)
    return lap


@pytest.fixture(scope="module")
def unstable_block():
    a = _block(40, 18)  # 27 followers; D = bound·I leaves an eigenvalue at Re −7.8
    assert np.linalg.eigvals(BOUND * a).real.min() < -1.0
    return a


def test_nested_construction_stabilises_within_the_bound(unstable_block):
    a = unstable_block
    built = _ballantine.nested(a, BOUND, deadline=time.perf_counter() + 60)
    d, solves, evals = built.d, built.iterations, built.evaluations
    assert np.abs(d).max() == pytest.approx(BOUND, rel=1e-12)
    margin = np.linalg.eigvals(d[:, None] * a).real.min()  # recomputed, not trusted
    assert margin > 0
    assert solves > 1 and evals > 0
    again = _ballantine.nested(a, BOUND, deadline=time.perf_counter() + 60).d
    assert np.array_equal(d, again)  # counts only: the same D to the last bit


def test_nested_construction_stops_at_the_time_cap(unstable_block):
    with pytest.raises(lapform.InfeasibleError, match="time cap"):
        _ballantine.nested(unstable_block, BOUND, deadline=time.perf_counter() - 1)


def test_nested_candidate_is_used_when_the_inductions_fail(unstable_block, monkeypatch):
    def fail(*args, **kwargs):
        raise lapform.InfeasibleError("stopped for the test")

    monkeypatch.setattr(_ballantine, "pivoted", fail)
    monkeypatch.setattr(_ballantine, "plain", fail)
    lap = _with_leaders(unstable_block)
    g = lapform.design_gains(lap, method="ballantine", bound=BOUND)
    assert g.method == "ballantine-nested"
    assert g.margin > 0
    lam = np.linalg.eigvals(g.d[2:, None] * unstable_block)
    assert lam.real.min() == pytest.approx(g.margin, rel=1e-9)


def test_chunked_induction_stops_at_its_eigen_solve_budget(unstable_block, monkeypatch):
    monkeypatch.setattr(_ballantine, "CHUNKED_ABOVE", 4)
    monkeypatch.setattr(_ballantine, "CHUNKS", 4)
    monkeypatch.setattr(_ballantine, "CHUNKED_BUDGET", 1e-9)
    with pytest.raises(lapform.InfeasibleError, match=r"spent its budget of .* whole-block"):
        _ballantine.plain(unstable_block, BOUND)


def test_no_stabilising_gains_message_says_why(unstable_block):
    # with no time, only D = bound·I is tried, and it is unstable: the message must not
    # blame the Laplacian, whose leading minors are nonzero
    with pytest.raises(lapform.InfeasibleError) as err:
        lapform.design_gains(_with_leaders(unstable_block), bound=BOUND, time_budget=1e-9)
    text = str(err.value)
    assert "exists in exact arithmetic" in text and "time cap" in text
    assert "may not be diagonally stabilisable" not in text


def test_a_capped_search_says_so_in_its_status():
    # the status read "BFGS: converged" with no evaluation spent
    lap = lapform.load_scenario("paper-six").position_laplacian
    g = lapform.design_gains(lap, bound=4, time_budget=1e-9)
    assert g.stats.time_capped and g.stats.status == "BFGS: stopped by the time cap"
    assert any("wall-time safety cap" in note for note in g.notes)


def test_slp_polish_is_skipped_above_its_size():
    assert _nlp.polish_steps(4000, 10) == 100
    assert _nlp.polish_steps(4000, _nlp.SLP_MAX_FOLLOWERS + 1) == 0


class TestFragileMargin:
    def test_a_margin_a_few_roundoffs_wide_is_flagged(self):
        a = np.diag([1.0, 1e-14]).astype(complex)
        note = _design._fragility_note(a, np.ones(2, complex), 1e-14 + 0j)
        assert note.startswith("numerically fragile") and "span" in note

    def test_a_margin_inside_roundoff_is_refused(self):
        a = np.diag([1.0, 1e-18]).astype(complex)
        with pytest.raises(lapform.InfeasibleError, match="rounding error"):
            _design._fragility_note(a, np.ones(2, complex), 1e-18 + 0j)


def test_a_lyapunov_matrix_lost_in_roundoff_is_not_reported_as_a_proof():
    from lapform._certify import Certificate

    ly = {"min_eig_P": -2e-3, "max_eig_AtP_PA": -0.5, "residual": 3e-2, "method": "per block"}
    lim = {"delay_margin": 1.0, "max_sample_period": 1.0}
    limits = {"formation": lim, "velocity": lim}
    cert = Certificate(
        True, 1e-11, 0.5, np.array([-1.0 + 0j]), lyapunov=ly, decay_rate=1e-11, limits=limits
    )
    assert cert.lyapunov_ok is False
    text = cert.summary()
    assert "FAILED in floating point" in text and "P ≻ 0" not in text
    good = dict(ly, min_eig_P=0.1)
    assert Certificate(True, 1.0, 0.5, np.array([-1.0 + 0j]), lyapunov=good).lyapunov_ok
    assert Certificate(True, 1.0, 0.5, np.array([-1.0 + 0j])).lyapunov_ok is None
