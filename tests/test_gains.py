"""Stabilising gains: paper known answers, every method's guarantees, errors."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import two_rooted_graphs
from hypothesis import given, settings
from hypothesis import strategies as st

import lapform
from lapform import (
    DegenerateDesignError,
    GainDesign,
    InputError,
    design_gains,
    design_weights,
    formation_margin,
    gain_spectrum,
)

D2 = [1, 1, -4j, -2, -2j, 1]


@pytest.fixture(scope="module")
def l2():
    return lapform.load_scenario("paper-six").position_laplacian


def assert_verified(design: GainDesign, lap, bound):
    """The design's own claims, recomputed from scratch."""
    a, f, leaders = lapform.follower_block(lap)
    lam = np.linalg.eigvals(design.d[f][:, None] * a)
    assert design.margin == pytest.approx(lam.real.min(), rel=1e-9, abs=1e-12)
    assert design.margin > 0 and design.stable
    assert np.all(np.abs(design.d[f]) <= bound * (1 + 1e-9))
    assert np.all(design.d[list(leaders)] == 1)
    if design.lower_bound is not None:
        assert design.lower_bound <= design.margin * (1 + 1e-7)


class TestPaper:
    def test_paper_d2_margin(self, l2):
        assert formation_margin(l2, D2) == pytest.approx(1.0571, abs=1e-4)
        lam = gain_spectrum(l2, D2)
        assert lam.shape == (4,) and lam[0].real == pytest.approx(1.0571, abs=1e-4)

    def test_l2_alone_is_unstable(self, l2):
        assert formation_margin(l2, np.ones(6)) < 0

    def test_paper_five_d1(self):
        s = lapform.load_scenario("paper-five")
        assert formation_margin(s.position_laplacian, s.gains) == pytest.approx(0.40, abs=0.01)

    @pytest.mark.parametrize("method", ["ballantine", "sdp", "nlp", "auto"])
    def test_every_method_respects_bound(self, l2, method):
        g = design_gains(l2, method=method, bound=4, seed=1, starts=2, time_budget=20)
        assert_verified(g, l2, 4)
        assert g.method == (method if method != "auto" else g.method)
        assert set(g.candidates) >= {"ballantine"}

    def test_auto_beats_the_paper(self, l2):
        g = design_gains(l2, bound=4, seed=0, starts=2, time_budget=20)
        assert g.margin > 1.0571
        assert g.margin >= max(g.candidates.values()) * (1 - 1e-12)
        assert_verified(g, l2, 4)

    def test_sdp_certificate_is_checked(self, l2):
        g = design_gains(l2, method="sdp", bound=4)
        assert g.lower_bound is not None and 0 < g.lower_bound <= g.margin
        a, f, _ = lapform.follower_block(l2)
        da = g.d[f][:, None] * a
        # a certified Hermitian bound must also hold for the real spectrum
        assert np.linalg.eigvals(da).real.min() >= g.lower_bound * (1 - 1e-7)

    def test_plain_matrix_and_laplacian_object_agree(self, l2):
        lap = lapform.laplacian_from_matrix(l2)
        a = design_gains(l2, method="ballantine", bound=4)
        b = design_gains(lap, method="ballantine", bound=4)
        np.testing.assert_allclose(a.d, b.d)

    def test_summary_and_dict(self, l2):
        import json

        g = design_gains(l2, method="ballantine", bound=4)
        assert "formation margin" in g.summary()
        d = json.loads(json.dumps(g.to_dict()))
        assert d["method"] == "ballantine" and len(d["d"]) == 6


class TestErrors:
    def test_unknown_method(self, l2):
        with pytest.raises(InputError, match="method must be one of"):
            design_gains(l2, method="magic")

    @pytest.mark.parametrize("bound", [0, -1, np.inf, np.nan])
    def test_bad_bound(self, l2, bound):
        with pytest.raises(InputError, match="bound"):
            design_gains(l2, bound=bound)

    def test_non_finite(self, l2):
        bad = l2.copy()
        bad[2, 3] = np.nan
        with pytest.raises(InputError, match="non-finite"):
            design_gains(bad)

    def test_zero_diagonal_block_is_degenerate(self):
        # L_ff = [[0, 1], [1, 0]]: every 1x1 leading minor vanishes in every order
        lap = np.array(
            [[0, 0, 0, 0], [0, 0, 0, 0], [0.5, 0.5, 0, -1], [0.5, 0.5, -1, 0]], dtype=complex
        )
        with pytest.raises(DegenerateDesignError, match="leading principal minors"):
            design_gains(lap)

    def test_leaders_must_match_laplacian(self, l2):
        lap = lapform.laplacian_from_matrix(l2)
        with pytest.raises(InputError, match="designed for leaders"):
            design_gains(lap, leaders=(2, 3))

    def test_wrong_gain_length(self, l2):
        with pytest.raises(InputError, match="expected 6 values"):
            formation_margin(l2, [1, 2, 3])


def random_design(case, seed):
    """Least-norm weights for a random generic shape, or None for a degenerate pair."""
    n, edges, roots = case
    rng = np.random.default_rng(seed)
    shape = rng.normal(size=n) + 1j * rng.normal(size=n)
    try:
        return design_weights(edges, shape, leaders=roots)
    except DegenerateDesignError:
        return None


class TestProperties:
    @settings(max_examples=200)
    @given(two_rooted_graphs(max_n=20), st.integers(0, 2**32 - 1))
    def test_ballantine_always_stabilises(self, case, seed):
        lap = random_design(case, seed)
        if lap is None:
            return
        g = design_gains(lap, method="ballantine", bound=3.0)
        assert_verified(g, lap, 3.0)

    @settings(max_examples=15)
    @given(two_rooted_graphs(max_n=12), st.integers(0, 2**32 - 1))
    def test_nlp_never_worse_than_ballantine_and_reproducible(self, case, seed):
        lap = random_design(case, seed)
        if lap is None:
            return
        b = design_gains(lap, method="ballantine", bound=5.0)
        g1 = design_gains(lap, method="nlp", bound=5.0, seed=seed % 1000, starts=1, time_budget=60)
        g2 = design_gains(lap, method="nlp", bound=5.0, seed=seed % 1000, starts=1, time_budget=60)
        assert_verified(g1, lap, 5.0)
        assert g1.margin >= b.margin * (1 - 1e-9)
        np.testing.assert_array_equal(g1.d, g2.d)
