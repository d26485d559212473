"""Stabilising gains: paper known answers, every method's guarantees, errors."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import two_rooted_graphs
from hypothesis import given, settings
from hypothesis import strategies as st

import lapform
from lapform import (
    DegenerateDesignError,
    GainDesign,
    InfeasibleError,
    InputError,
    design_gains,
    design_weights,
    formation_margin,
    gain_spectrum,
)

#: The nominal design (the default designs for gain errors and saturation).
NOMINAL = {"relative_error": 0.0, "min_scaling": 1.0}

D2 = [1, 1, -4j, -2, -2j, 1]


@pytest.fixture(scope="module")
def l2():
    return lapform.load_scenario("paper-six").position_laplacian


def assert_verified(design: GainDesign, lap, bound):
    """The design's own claims, recomputed from scratch."""
    import scipy.linalg

    a, f, leaders = lapform.follower_block(lap)
    m = design.d[f][:, None] * a
    lam, left, right = scipy.linalg.eig(m, left=True, right=True)
    # the design computes its margin block by block: the two agree to the leftmost
    # eigenvalue's rounding-error bound κ·ε·‖D L_ff‖ (optimised spectra are nearly
    # defective there: κ reaches 3e10 on a 93-follower block)
    j = int(np.argmin(lam.real))
    x, y = right[:, j], left[:, j]
    kappa = np.linalg.norm(x) * np.linalg.norm(y) / abs(np.vdot(y, x))
    rounding = kappa * np.finfo(float).eps * np.linalg.norm(m)
    assert abs(design.margin - lam.real.min()) <= max(1e-9 * abs(design.margin), 1e-12, rounding)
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
        starts = {"starts": 2} if method in ("nlp", "auto") else {}
        g = design_gains(l2, method=method, bound=4, seed=1, **starts)
        assert_verified(g, l2, 4)
        assert method == "auto" or g.method.startswith(method)
        assert set(g.candidates) >= {"ballantine"}

    def test_auto_beats_the_paper(self, l2):
        g = design_gains(l2, bound=4, seed=0, starts=2)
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
        assert d["method"].startswith("ballantine") and len(d["d"]) == 6
        assert d["delay_margin"] == pytest.approx(g.delay_margin)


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

    @pytest.mark.parametrize("fmt", [np.asarray, sp.csr_array])
    @pytest.mark.parametrize(
        "call",
        [
            lambda m: design_gains(m),
            lambda m: lapform.deployment_limits(m, np.ones(m.shape[0])),
            lambda m: lapform.formation_margin(m, np.ones(m.shape[0])),
        ],
        ids=["design_gains", "deployment_limits", "formation_margin"],
    )
    def test_listening_leader_is_refused(self, l2, fmt, call):
        # leader 0 listens to follower 2: the loop is no longer block triangular, so a
        # result from the follower block alone would be wrong (and was returned before)
        bad = np.array(l2, dtype=complex)
        bad[0, 2], bad[0, 0] = -1.0, 1.0
        with pytest.raises(InputError, match="row 0 of the Laplacian is nonzero, but 0 is a"):
            call(fmt(bad))
        with pytest.raises(InputError, match="row 1 of the Laplacian is nonzero"):
            call(fmt(np.where(np.arange(len(bad))[:, None] == 1, 1e-300, l2)))

    @pytest.mark.parametrize("fmt", [np.asarray, sp.csr_array, lapform.laplacian_from_matrix])
    @pytest.mark.parametrize("scale", [1e-60, 1e60, 1e160])
    @pytest.mark.parametrize(
        "call",
        [
            lambda m: design_gains(m, bound=4),
            lambda m: design_gains(m, bound=4, sample_period=1e-3),
            lambda m: lapform.deployment_limits(m, [1, 1, -4j, -2, -2j, 1]),
        ],
        ids=["design_gains", "design_gains-h", "deployment_limits"],
    )
    def test_laplacian_beyond_the_float_range_of_its_limits(self, l2, fmt, scale, call):
        # at 1e160, |λ|² overflowed: design_gains returned a stable design with
        # max_sample_period 0 and, with a sample period, raised InfeasibleError saying a
        # stabilising D exists; at 1e-160 the searches divided by zero
        with pytest.raises(InputError, match=r"largest follower entry is .* outside \[1e-50"):
            call(fmt(np.asarray(l2) * scale))

    def test_gains_at_the_end_of_the_float_range(self, l2):
        # the loop's numbers scale exactly with D: 2 Re λ/|λ|² read 0 once |λ|² overflowed,
        # and the transient's peak search overflowed (RuntimeWarning) at gains of 1e-200
        import warnings

        d2 = np.array([1, 1, -4j, -2, -2j, 1])
        ref = lapform.deployment_limits(l2, d2)
        for s in (1e200, 1e-200):
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                lim = lapform.deployment_limits(l2, np.r_[1, 1, s * d2[2:]])
            assert lim.max_sample_period == pytest.approx(ref.max_sample_period / s, rel=1e-12)
            assert lim.delay_margin == pytest.approx(ref.delay_margin / s, rel=1e-12)
            assert lim.transient_peak == pytest.approx(ref.transient_peak, rel=1e-9)
            assert lim.transient_path == pytest.approx(ref.transient_path, rel=1e-9)

    def test_singular_block_is_degenerate(self):
        # L_ff = [[4, -4, 0], [-1, 0, 1], [0, -1, 1]] is strongly connected with nonzero
        # leading minors in some order, but det = 0: every D leaves an eigenvalue at 0.
        # A "stable" design of margin 1e-14 (flagged fragile) was returned before.
        lap = np.zeros((5, 5), dtype=complex)
        lap[2:, 2:] = [[4, -4, 0], [-1, 0, 1], [0, -1, 1]]
        lap[2:, 0] = -lap[2:, 2:].sum(axis=1)
        assert abs(np.linalg.det(lap[2:, 2:])) < 1e-12
        with pytest.raises(DegenerateDesignError, match="determinant of its entries is exactly 0"):
            design_gains(lap)

    def test_far_from_singular_in_its_eigenvalues_is_not_refused(self):
        # I + 1e9 below the diagonal: singular to numpy.linalg.matrix_rank (σ_min
        # underflows), yet det = 1 and every eigenvalue is 1; the exact test clears it
        from lapform.gains._design import _check_rank

        a = (np.eye(40) + np.diag(np.full(39, 1e9), -1)).astype(complex)
        assert np.linalg.matrix_rank(a) < 40
        _check_rank(a)  # no error
        a[5] = a[4]  # now it is singular
        with pytest.raises(DegenerateDesignError, match="exactly 0"):
            _check_rank(a)

    @pytest.mark.parametrize(
        "h, match",
        [
            (np.eye(3), "H must be 6 x 6 like L"),
            (np.ones((6, 6)), "row 0 of H is nonzero, but 0 is a leader"),
            (np.full((6, 6), np.nan), "H has non-finite entries"),
            (np.diag([0, 0, 1, 1, 1, 1.0]), r"row 2 of H does not sum to zero.*H\[2,2\]"),
        ],
    )
    def test_bad_velocity_laplacian(self, h, match):
        # these were designed for and only noted ("velocity Laplacian not checked")
        lap = lapform.load_scenario("paper-six").position_laplacian
        with pytest.raises(InputError, match="velocity_laplacian: " + match):
            design_gains(lap, bound=4, velocity_laplacian=h)

    def test_leaders_must_match_laplacian(self, l2):
        lap = lapform.laplacian_from_matrix(l2)
        with pytest.raises(InputError, match="designed for leaders"):
            design_gains(lap, leaders=(2, 3))

    @pytest.mark.parametrize(
        "kwargs, match",
        [
            ({"bound": "4"}, "bound must be a number"),
            ({"seed": -1}, "seed must be >= 0"),
            ({"seed": 1.5}, "seed must be an integer"),
            ({"starts": -3}, "starts must be >= 0"),
            ({"effort": 0}, "effort must be >= 1"),
            ({"delay": -0.1}, "delay must be a positive"),
            ({"sample_period": 0}, "sample_period must be a positive"),
            ({"damping": 0}, "damping must be a positive"),
            ({"damping": True}, "damping must be a positive number"),
            ({"slack": -1}, "slack must be a number between 0 and 100"),
            ({"slack": 1e308}, "slack must be a number between 0 and 100"),
            ({"delay": 1e300}, "delay must be between 1e-12 and 1e\\+12, got 1e\\+300"),
            ({"max_modulus": 1e-300}, "max_modulus must be between 1e-12"),
            ({"bound": 1e300}, "bound must be <= 1e\\+12"),
            ({"bound": 1e-300}, "bound must be >= 1e-12"),
            ({"nlp_solver": "magic"}, "nlp_solver must be one of"),
            ({"region": {"delay": 0.1, "lag": 1}}, "unknown key"),
            ({"region": {"delay": 0.1}, "slack": 0.3}, "and slack\\); put slack in the region"),
            ({"workers": 0}, "workers must be >= 1"),
            ({"workers": 99}, "workers must be <= 4"),
        ],
    )
    def test_bad_arguments(self, l2, kwargs, match):
        with pytest.raises(InputError, match=match):
            design_gains(l2, **kwargs)

    def test_unreachable_sector_names_damping(self, l2, monkeypatch):
        # without the real-spectrum construction (as on blocks above its size limit) no
        # construction lies in a sector of slope 0.5, and none of them searches
        monkeypatch.setattr(lapform.gains._ballantine, "REAL_MAX_FOLLOWERS", 0)
        with pytest.raises(InfeasibleError, match="damping sector") as err:
            design_gains(l2, bound=4, method="ballantine", damping=0.5)
        assert "found no D" in str(err.value) and "closest design reached" in str(err.value)
        # and it says that such a D exists, and why lapform did not construct it
        assert "Ballantine's theorem" in str(err.value)
        assert "blocks of at most 0 followers (this one has 4)" in str(err.value)

    def test_a_method_that_misses_the_region_points_to_auto(self, l2):
        # the SDP does not know the sector; a constructive candidate lies inside it
        with pytest.raises(InfeasibleError, match="use method='auto'"):
            design_gains(l2, bound=4, method="sdp", damping=1.0)

    def test_options_the_method_does_not_use_are_named(self, l2):
        with pytest.warns(lapform.LapformWarning, match=r"ignored: effort=300, starts=2 \(me"):
            design_gains(l2, bound=4, method="ballantine", effort=300, starts=2)
        with pytest.warns(lapform.LapformWarning, match=r"slack=0.5 \(no delay or sample"):
            design_gains(l2, bound=4, method="ballantine", slack=0.5)
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("error")
            design_gains(l2, bound=4, method="sdp", solver="CLARABEL", sdp_iterations=2)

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

    @settings(max_examples=100, deadline=None)
    @given(two_rooted_graphs(max_n=40), st.integers(0, 2**32 - 1))
    def test_the_real_spectrum_construction_is_real(self, case, seed):
        import scipy.linalg

        from lapform.gains._ballantine import REAL_TOL, real

        lap = random_design(case, seed)
        if lap is None:
            return
        a, _, _ = lapform.follower_block(lap)
        a = a.toarray() if sp.issparse(a) else a
        try:
            d = real(a, 3.0).d
        except DegenerateDesignError:  # a zero leading minor in every order
            return
        assert np.abs(d).max() == pytest.approx(3.0, rel=1e-12)
        m = d[:, None] * a
        lam, left, right = scipy.linalg.eig(m, left=True, right=True)
        assert lam.real.min() > 0
        # real to REAL_TOL as the construction computed them; recomputed here, each
        # eigenvalue moves by its condition number 1/|yᴴx| times k·eps·‖M‖ at most
        kappa = 1 / np.abs(np.sum(left.conj() * right, axis=0))
        eps = np.finfo(float).eps
        slack = REAL_TOL * np.abs(lam) + 2 * a.shape[0] * kappa * eps * np.linalg.norm(m)
        assert np.all(np.abs(lam.imag) <= slack)

    @settings(max_examples=12, deadline=None)
    @given(two_rooted_graphs(max_n=12), st.integers(0, 2**32 - 1))
    def test_auto_never_beaten_and_reproducible(self, case, seed):
        lap = random_design(case, seed)
        if lap is None:
            return
        opts = {"bound": 5.0, "seed": seed % 1000, "starts": 2, "effort": 400, **NOMINAL}
        auto = design_gains(lap, **opts)
        again = design_gains(lap, **opts)
        np.testing.assert_array_equal(auto.d, again.d)
        assert_verified(auto, lap, 5.0)
        for method in ("ballantine", "nlp"):
            # the constructions take no effort or starts (and would warn of them)
            own = opts if method == "nlp" else {"bound": 5.0, "seed": opts["seed"], **NOMINAL}
            single = design_gains(lap, method=method, **own)
            assert auto.margin >= single.margin * (1 - 1e-12)
        for name in ("ballantine-plain", "uniform"):
            if name in auto.candidates:
                assert auto.margin >= auto.candidates[name]

    @settings(max_examples=8, deadline=None)
    @given(two_rooted_graphs(max_n=10), st.integers(0, 2**32 - 1))
    def test_the_robust_default_picks_its_best_scored_candidate(self, case, seed):
        # by default every candidate is ranked by what survives (robust_score); the one
        # returned is the best stable one, its score recomputed from its own gains
        from lapform.gains._robust import robust_score
        from lapform.graph import strong_blocks

        lap = random_design(case, seed)
        if lap is None:
            return
        g = design_gains(lap, bound=5.0, seed=seed % 1000, starts=2, effort=400)
        assert (g.relative_error, g.min_scaling) == (0.01, 0.1)
        assert_verified(g, lap, 5.0)
        assert g.robust is not None and g.robust.margin == pytest.approx(g.margin)
        a, f, _ = lapform.follower_block(lap)
        a = np.asarray(a.todense() if hasattr(a, "todense") else a)
        singles, _, blocks = strong_blocks(a)
        if singles.size or len(blocks) != 1:
            return  # block-wise designs rank each block's candidates on their own
        assert g.method in g.candidates
        assert g.candidates[g.method] == max(g.candidates.values())
        score = robust_score(g.d[f][:, None] * a, 0.01, 0.1)
        assert score == pytest.approx(g.candidates[g.method], rel=1e-9)

    @settings(max_examples=12, deadline=None)
    @given(
        two_rooted_graphs(max_n=10),
        st.integers(0, 2**32 - 1),
        st.sampled_from(["delay", "sample_period", "damping", "max_modulus", "all", "narrow"]),
    )
    def test_region_designs_lie_in_their_region(self, case, seed, which):
        lap = random_design(case, seed)
        if lap is None:
            return
        region = {"delay": 0.05, "sample_period": 0.033, "damping": 1.5, "max_modulus": 8.0}
        if which == "narrow":
            kw = {"damping": 1e-3}
        else:
            kw = region if which == "all" else {which: region[which]}
        # scaling meets delay, period and speed; the real-spectrum construction meets
        # any sector (Ballantine's theorem), so every region is met
        g = design_gains(lap, bound=5.0, starts=1, effort=300, **kw)
        assert_verified(g, lap, 5.0)
        a, f, _ = lapform.follower_block(lap)
        lam = np.linalg.eigvals(g.d[f][:, None] * a)
        if "delay" in kw:
            tau = 0.05 * 1.1
            assert np.all(np.abs(np.angle(lam)) + tau * np.abs(lam) <= np.pi / 2 + 1e-9)
        if "sample_period" in kw:
            assert np.all(np.abs(1 - 0.033 * 1.1 * lam) <= 1 + 1e-9)
        if "damping" in kw:
            assert np.all(np.abs(lam.imag) <= kw["damping"] * lam.real * (1 + 1e-9))
        if "max_modulus" in kw:
            assert np.all(np.abs(lam) <= 8.0 * (1 + 1e-9))


class TestDeployment:
    def test_paper_d2_limits(self, l2):
        lim = lapform.deployment_limits(l2, D2)
        assert lim.delay_margin == pytest.approx(0.0115, abs=5e-5)
        assert lim.max_sample_period == pytest.approx(0.0230, abs=5e-5)
        assert lim.margin == pytest.approx(1.0571, abs=1e-4)
        assert lim.transient_peak >= 1.0 and lim.transient_path > 0

    def test_limits_match_the_region_formulas(self, l2):
        lam = gain_spectrum(l2, D2)
        lim = lapform.deployment_limits(l2, D2)
        # just below the bounds the conditions hold, just above they fail
        h = lim.max_sample_period
        assert np.all(np.abs(1 - 0.999 * h * lam) < 1)
        assert np.any(np.abs(1 - 1.001 * h * lam) > 1)
        tau = lim.delay_margin
        assert np.all(np.abs(np.angle(lam)) + 0.999 * tau * np.abs(lam) < np.pi / 2)

    def test_a_period_or_delay_at_the_limit_is_not_stable(self, l2):
        # at h = h_max one mode has |1 − hλ| = 1 and at τ = τ* a root sits on the axis:
        # marginal, so outside the region (a Controller refuses h_max too)
        lam = gain_spectrum(l2, D2)
        lim = lapform.deployment_limits(l2, D2)
        for key, value in (("sample_period", lim.max_sample_period), ("delay", lim.delay_margin)):
            assert lapform.Region(**{key: value}, slack=0).violations(lam)
            assert not lapform.Region(**{key: value * (1 - 1e-9)}, slack=0).violations(lam)

    def test_transient_path_is_scale_free(self, l2):
        # scaling D changes the speed along the transient, not the path
        a = lapform.deployment_limits(l2, D2)
        b = lapform.deployment_limits(l2, [1, 1] + [3 * z for z in D2[2:]])
        assert b.transient_path == pytest.approx(a.transient_path, rel=1e-3)
        assert b.transient_peak == pytest.approx(a.transient_peak, rel=1e-3)

    def test_design_for_a_30hz_loop_with_delay(self, l2):
        g = design_gains(l2, bound=4, sample_period=1 / 30, delay=0.05)
        assert g.max_sample_period >= 1.1 / 30 * (1 - 1e-9)
        assert g.delay_margin >= 0.055 * (1 - 1e-9)
        assert g.margin > 0
        lim = lapform.deployment_limits(l2, g)
        assert lim.max_sample_period == pytest.approx(g.max_sample_period, rel=1e-9)

    def test_another_teams_design_is_refused(self, l2):
        # a 4-robot design has 4 gains, as many as the six robots have followers: it
        # must not be read as their follower gains
        rng = np.random.default_rng(0)
        lap4 = design_weights(lapform.random_two_rooted(4, seed=rng), rng.normal(size=4) + 1j)
        g4 = design_gains(lap4, bound=4)
        with pytest.raises(InputError, match=r"the GainDesign has 4 gains.*has 6 agents"):
            lapform.deployment_limits(l2, g4)
        with pytest.raises(InputError, match="the GainDesign has 4 gains"):
            lapform.formation_margin(l2, g4)

    def test_unstable_gains_have_no_limits(self, l2):
        with pytest.raises(InputError, match="not stable"):
            lapform.deployment_limits(l2, np.ones(6))

    def test_velocity_loop_reported(self, l2):
        s = lapform.load_scenario("paper-six")
        g = design_gains(l2, bound=4, sample_period=0.5, velocity_laplacian=s.velocity_laplacian)
        assert any("H_ff alone violates" in note for note in g.notes)

    # M = [[λ, b], [0, λ]]: e^{−Mt} = e^{−λt}[[1, −bt], [0, 1]] and, with a unitary
    # diagonal scaling, ‖[[λ, β], [0, λ]]‖₂ = (|β| + √(|β|² + 4|λ|²))/2, so the peak and
    # the path are one-dimensional integrals known to quad's accuracy (1e-10)
    @pytest.mark.parametrize("lam", [1.0, 1.0 + 3.0j, 0.2 - 0.5j])
    def test_transient_of_a_jordan_pair_matches_the_closed_form(self, lam):
        from scipy.integrate import quad
        from scipy.optimize import minimize_scalar

        b = 20.0

        def norm2(mod, beta):
            return 0.5 * (beta + np.sqrt(beta**2 + 4 * mod**2))

        def phi(t):
            return np.exp(-lam.real * t) * norm2(1.0, b * t)

        def mphi(t):
            return np.exp(-lam.real * t) * norm2(abs(lam), b * abs(1 - lam * t))

        t_peak = minimize_scalar(lambda t: -phi(t), bounds=(0, 5 / lam.real), method="bounded")
        peak = max(1.0, -t_peak.fun)
        kink = (1 / lam).real  # where |1 − λt| is least (zero for a real λ)
        path = quad(mphi, 0, kink, epsabs=0, epsrel=1e-12)[0]
        path += quad(mphi, kink, np.inf, epsabs=0, epsrel=1e-12, limit=200)[0]
        lap = np.zeros((4, 4), dtype=complex)
        lap[2:, 2:] = [[lam, b], [0, lam]]
        lap[2:, 0] = -lap[2:, 2:].sum(axis=1)  # L·1 = 0: a Laplacian with this L_ff
        lim = lapform.deployment_limits(lap, [1, 1])
        assert lim.transient_norm == "2"
        # documented accuracy: the refined peak to 1e-6, the path to 2e-4 at a kink
        assert lim.transient_peak == pytest.approx(peak, rel=1e-6)
        assert lim.transient_path == pytest.approx(path, rel=2e-4)

    def test_large_teams_get_the_spectral_numbers_without_the_transient(self, l2, monkeypatch):
        full = lapform.deployment_limits(l2, D2)
        monkeypatch.setattr(lapform.gains._region, "TRANSIENT_MAX_FOLLOWERS", 3)
        lim = lapform.deployment_limits(l2, D2)
        assert lim.transient_norm is None
        assert np.isnan(lim.transient_peak) and np.isnan(lim.transient_path)
        assert lim.to_dict()["transient_path"] is None
        assert "transient not computed" in lim.summary()
        for key in ("margin", "delay_margin", "max_sample_period", "damping", "max_modulus"):
            assert getattr(lim, key) == pytest.approx(getattr(full, key), rel=1e-12)
        with pytest.warns(lapform.LapformWarning, match="dense 4 x 4 loop"):
            forced = lapform.deployment_limits(l2, D2, transient=True)
        assert forced.transient_path == full.transient_path
        assert lapform.deployment_limits(l2, D2, transient=False).transient_norm is None
        with pytest.raises(InputError, match="transient must be True, False or None"):
            lapform.deployment_limits(l2, D2, transient="yes")

    def test_block_eigenvalues_are_the_whole_spectrum(self):
        # a permuted block-triangular matrix with well-separated eigenvalues: the blocks'
        # spectra together are the whole one, to the dense solver's accuracy
        rng = np.random.default_rng(2)
        sizes = [1, 3, 1, 5, 2]
        k = sum(sizes)
        m = np.triu(rng.normal(size=(k, k)) + 1j * rng.normal(size=(k, k)), 1)
        start = 0
        for size in sizes:
            blk = slice(start, start + size)
            m[blk, blk] = rng.normal(size=(size, size)) + 1j * rng.normal(size=(size, size))
            start += size
        perm = rng.permutation(k)
        m = m[np.ix_(perm, perm)]
        got = np.sort_complex(lapform.gains._spectrum.block_eigvals(m))
        want = np.sort_complex(np.linalg.eigvals(m))
        np.testing.assert_allclose(got, want, atol=1e-10)
        got_sparse = np.sort_complex(lapform.gains._spectrum.block_eigvals(sp.csr_array(m)))
        np.testing.assert_allclose(got_sparse, want, atol=1e-10)

    def test_sparse_and_block_triangular_inputs_give_the_dense_spectrum(self):
        # a sparse team with single followers and cycles: the limits come block by
        # block and must equal those of the whole dense spectrum
        rng = np.random.default_rng(4)
        n = 60
        lap = design_weights(
            lapform.random_two_rooted(n, extra=6, seed=rng), rng.normal(size=n) * (1 + 1j)
        )
        g = design_gains(lap, bound=10, effort=200)
        a, f, _ = lapform.follower_block(lap)
        lam = np.linalg.eigvals(g.d[f][:, None] * a)
        want = lapform.gains._region.spectrum_limits(lam)
        for given_lap in (lap, lap.sparse(), lap.dense()):
            lim = lapform.deployment_limits(given_lap, g.d, transient=False)
            for key, value in want.items():
                assert getattr(lim, key) == pytest.approx(value, rel=1e-9)
        ff, _, _ = lapform.follower_block(lap, sparse=True)
        assert sp.issparse(ff) and np.array_equal(ff.toarray(), a)


REPRO = """
import numpy as np, lapform
rng = np.random.default_rng(5)
edges = lapform.random_two_rooted({n}, extra={n}, seed=rng)
lap = lapform.design_weights(edges, rng.normal(size={n}) + 1j * rng.normal(size={n}))
g = lapform.design_gains(lap, bound=10, seed=3, effort={effort})
print(g.d.tobytes().hex())
"""


# 16 robots: one thread; 44 robots: a block of 32+ followers, designed on worker threads
@pytest.mark.parametrize("n, effort", [(16, 1500), (44, 400)])
def test_same_seed_same_gains_in_two_processes_one_under_load(n, effort):
    import subprocess
    import sys

    script = REPRO.format(n=n, effort=effort)
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        runs = [
            subprocess.run(
                [sys.executable, "-c", script], capture_output=True, text=True, check=True
            ).stdout
            for _ in range(2)
        ]
    finally:
        busy.kill()
    quiet = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True
    ).stdout
    assert runs[0] == runs[1] == quiet and len(quiet) > 100


# damping 2.8: the design without the sector (4.05) leaves it, so the sector search runs
@pytest.mark.parametrize("region", [{}, {"delay": 0.02}, {"damping": 2.8}])
def test_workers_do_not_change_the_gains(region):
    # a strongly connected block above PARALLEL_MIN_FOLLOWERS, so the screenings run
    # side by side and the polish computes line-search trials ahead
    from lapform.gains import _bfgs
    from lapform.graph import strong_blocks

    rng = np.random.default_rng(11)
    edges = lapform.random_two_rooted(44, extra=44, seed=rng)
    lap = lapform.design_weights(edges, rng.normal(size=44) + 1j * rng.normal(size=44))
    _, _, blocks = strong_blocks(np.asarray(lap.dense())[2:, 2:])
    assert max(b.size for b in blocks) >= _bfgs.PARALLEL_MIN_FOLLOWERS
    runs = [
        design_gains(lap, method="nlp", effort=400, workers=w, time_budget=None, **region)
        for w in (1, 2, 3)
    ]
    assert runs[0].stats.evaluations > 100
    if "damping" in region:
        assert any("moved into the sector" in note for note in runs[0].notes)
    for g in runs[1:]:
        assert g.d.tobytes() == runs[0].d.tobytes()
        assert g.stats.evaluations == runs[0].stats.evaluations


def test_large_dense_design_warns_of_its_memory(monkeypatch):
    from lapform.gains import _design

    monkeypatch.setattr(_design, "DENSE_WARN_FOLLOWERS", 3)
    lap = lapform.load_scenario("paper-six").position_laplacian
    with pytest.warns(lapform.LapformWarning, match=r"dense 4 x 4 follower block: about"):
        lapform.design_gains(lap, method="ballantine", bound=4)


def test_block_triangular_teams_are_designed_block_by_block():
    # two strongly connected blocks of 4 and 5 followers and single followers between
    rng = np.random.default_rng(11)
    n = 16
    lap = np.zeros((n, n), dtype=complex)
    for i in range(2, n):
        src = rng.choice(i, size=2, replace=False)  # hears two earlier agents
        lap[i, src] = -(rng.normal(size=2) + 1j * rng.normal(size=2))
    for lo, hi in ((3, 7), (9, 14)):  # back edges close each block into a cycle
        lap[lo, hi - 1] = -(rng.normal() + 1j * rng.normal())
    np.fill_diagonal(lap, 0)
    lap[np.arange(2, n), np.arange(2, n)] = -lap[2:].sum(axis=1)
    g = lapform.design_gains(lap, bound=5.0)
    a = lap[2:, 2:]
    lam = np.linalg.eigvals(g.d[2:, None] * a)
    assert g.margin == pytest.approx(lam.real.min(), rel=1e-12)
    assert np.abs(g.d).max() <= 5.0 * (1 + 1e-12)
    assert any("block by block" in note for note in g.notes)
    # the single followers get the exactly optimal gain: eigenvalue 5·|a_ii|
    singles = [i for i in range(2, n) if not (3 <= i < 7 or 9 <= i < 14)]
    for i in singles:
        assert g.d[i] * lap[i, i] == pytest.approx(5.0 * abs(lap[i, i]), rel=1e-12)
    # each block is designed as it would be alone
    for lo, hi in ((3, 7), (9, 14)):
        sub = lap[np.ix_([0, 1, *range(lo, hi)], [0, 1, *range(lo, hi)])].copy()
        np.fill_diagonal(sub, 0)
        sub[2:, 2:] = lap[lo:hi, lo:hi] - np.diag(np.diag(lap[lo:hi, lo:hi]))
        sub[2:, 0] = -np.diag(lap[lo:hi, lo:hi]) - sub[2:, 1:].sum(axis=1)
        sub[np.arange(2, sub.shape[0]), np.arange(2, sub.shape[0])] = np.diag(lap[lo:hi, lo:hi])
        alone = lapform.design_gains(sub, bound=5.0)
        np.testing.assert_array_equal(g.d[lo:hi], alone.d[2:])


def test_a_large_sparse_team_is_never_densified(monkeypatch):
    # 3000 robots with a few cycles: only the small strongly connected blocks may be made
    # dense; the result is checked against the dense spectrum of the whole loop
    rng = np.random.default_rng([7, 3000])
    n = 3000
    edges = lapform.random_two_rooted(n, extra=30, seed=rng)
    lap = design_weights(edges, rng.normal(size=n) + 1j * rng.normal(size=n), check=False)
    a = lap.dense()[2:, 2:]
    sizes = []
    real_toarray = sp.csr_array.toarray

    def spy(self, *args, **kwargs):
        sizes.append(self.shape[0])
        return real_toarray(self, *args, **kwargs)

    monkeypatch.setattr(sp.csr_array, "toarray", spy)
    g = design_gains(lap, bound=1.0, effort=50, region=lapform.Region(sample_period=0.5))
    lim = lapform.deployment_limits(lap, g)
    monkeypatch.undo()
    assert sizes and max(sizes) < 100  # blocks only, never the 2998 x 2998 loop
    lam = np.linalg.eigvals(g.d[2:, None] * a)
    assert g.margin == pytest.approx(lam.real.min(), rel=1e-9)
    assert lim.max_sample_period == pytest.approx(np.min(2 * lam.real / np.abs(lam) ** 2), rel=1e-9)
    assert not lapform.Region(sample_period=0.5).violations(lam)
    assert lim.transient_norm is None  # above TRANSIENT_MAX_FOLLOWERS by default


def test_a_region_holds_on_every_block_of_an_acyclic_team():
    rng = np.random.default_rng(2)
    edges = lapform.random_two_rooted(30, extra=0, seed=rng)
    lap = lapform.design_weights(edges, rng.normal(size=30) + 1j * rng.normal(size=30))
    g = lapform.design_gains(lap, bound=10.0, sample_period=0.05)
    assert g.max_sample_period >= 0.05 * 1.1 * (1 - 1e-9)
    assert g.margin > 0 and not g.region.violations(g.eigenvalues)


def _random_block(k, seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(k, k)) + 1j * rng.normal(size=(k, k))
    return a * (rng.random((k, k)) < 0.4) + np.diag(rng.normal(size=k) + 1j * rng.normal(size=k))


@pytest.mark.parametrize("shares", [None, (0.85, 0.10, 0.05), (0.98, 0.01, 0.01)])
def test_polish_keeps_to_the_count_and_reports_a_true_margin(shares):
    import math

    from lapform.gains import _bfgs
    from lapform.gains._region import Region

    a = _random_block(10, 3)
    rng = np.random.default_rng(0)
    starts = [5 * np.exp(2j * np.pi * rng.random(10)) for _ in range(4)]
    d, value, f = _bfgs.optimise(
        a, 10.0, Region(), starts, evals=300, deadline=math.inf, polish_shares=shares
    )
    assert 0 < f.evals <= 300
    assert value == pytest.approx(np.linalg.eigvals(d[:, None] * a).real.min(), rel=1e-12)
    assert np.abs(d).max() <= 10 * (1 + 1e-12)


def test_a_second_survivor_never_lowers_the_margin():
    import math

    from lapform.gains import _bfgs
    from lapform.gains._region import Region

    for seed in range(3):
        a = _random_block(8, seed)
        rng = np.random.default_rng(seed)
        starts = [5 * np.exp(2j * np.pi * rng.random(8)) for _ in range(5)]
        kw = {"evals": 2000, "deadline": math.inf, "polish_shares": (0.85, 0.10, 0.05)}
        _, one, f1 = _bfgs.optimise(a, 10.0, Region(), starts, survivors=1, **kw)
        _, two, f2 = _bfgs.optimise(a, 10.0, Region(), starts, survivors=2, **kw)
        assert two >= one and f2.evals >= f1.evals


def test_off_the_damping_sector_a_larger_margin_is_not_penalised():
    # m·s with s < 0 would reward shrinking the margin, so stable designs outside the
    # sector sat below their unstable neighbours; the objective must not fall when D
    # is scaled up (which keeps every |Im λ|/Re λ) and must rise towards the sector
    from lapform.gains import _bfgs
    from lapform.gains._region import Region

    a = _random_block(6, 1)
    a = 0.3 * a + np.diag(np.diagonal(a))  # conjugate-phase gains stabilise it
    diag = np.diagonal(a)
    d = 4 * np.conj(diag) / np.abs(diag)
    lam = np.linalg.eigvals(d[:, None] * a)
    ratio = float(np.max(np.abs(lam.imag) / lam.real))
    assert lam.real.min() > 0 and ratio > 0.1
    f = _bfgs.Objective(a, 10.0, Region(damping=ratio / 4), max_evals=100, deadline=np.inf)
    f.scale = float(np.median(np.abs(lam)))
    value = [-f.evaluate(f.x_of(s * d))[0] for s in (1.0, 1.5, 2.0)]
    assert value[0] < 0 and value[1] >= value[0] - 1e-12 and value[2] >= value[1] - 1e-12
    wider = _bfgs.Objective(a, 10.0, Region(damping=ratio / 2), max_evals=100, deadline=np.inf)
    wider.scale = f.scale
    assert -wider.evaluate(wider.x_of(d))[0] > value[0]


def test_a_sector_that_does_not_bind_leaves_unstable_points_to_the_margin():
    # every unstable eigenvalue lies outside any sector, but only by what instability
    # alone accounts for when the sector is wide: the objective there must be the plain
    # margin's (an angular pull would send the search elsewhere; on five 60-robot teams
    # with c = 1000 it lost 13 % against the design without a sector)
    from lapform.gains import _bfgs
    from lapform.gains._region import Region

    a = _random_block(6, 2)
    rng = np.random.default_rng(5)
    plain = _bfgs.Objective(a, 10.0, Region(), max_evals=100, deadline=np.inf)
    wide = _bfgs.Objective(a, 10.0, Region(damping=1e6), max_evals=100, deadline=np.inf)
    seen = 0
    for _ in range(20):
        x = np.concatenate([rng.uniform(0.2, 1.4, 6), rng.uniform(-np.pi, np.pi, 6)])
        if np.linalg.eigvals(plain.d_of(x)[:, None] * a).real.min() >= 0:
            continue
        seen += 1
        for f in (plain, wide):
            f.scale, f.tau, f.rel = 3.0, 0.3, 0.1
        v0, g0, _, _ = plain.evaluate(x)
        v1, g1, _, _ = wide.evaluate(x)
        assert v1 == pytest.approx(v0, rel=1e-12)
        np.testing.assert_allclose(g1, g0, rtol=1e-12, atol=1e-12 * np.abs(g0).max())
    assert seen >= 5


@pytest.mark.parametrize("seed", [0, 1])
def test_a_sector_the_design_already_meets_gives_that_design(seed):
    # the sector is unchanged by scaling, so the design without it is searched first and
    # kept when it lies inside: a wider sector than needed must not cost margin (it
    # cost 5-20 % on seeded 30- and 60-robot teams when the sector shaped the search)
    rng = np.random.default_rng(seed)
    edges = lapform.random_two_rooted(16, extra=16, seed=rng)
    lap = design_weights(edges, rng.normal(size=16) + 1j * rng.normal(size=16))
    # (the nominal design: a robust one is chosen among candidates by its robust score,
    # and a sector adds the real-spectrum candidate, which may score better)
    free = design_gains(lap, bound=10, effort=800, **NOMINAL)
    assert free.damping > 0.1
    kept = design_gains(lap, bound=10, effort=800, damping=1.2 * free.damping, **NOMINAL)
    np.testing.assert_array_equal(kept.d, free.d)
    tight = design_gains(lap, bound=10, effort=800, damping=0.7 * free.damping, **NOMINAL)
    assert_verified(tight, lap, 10)
    assert tight.damping <= 0.7 * free.damping * (1 + 1e-9)
    assert any("leaves it" in note for note in tight.notes)
    assert tight.stats.evaluations > free.stats.evaluations


def test_a_narrow_sector_keeps_the_point_moved_into_it():
    # |Im λ| <= 1e-9 Re λ: the Gauss-Newton steps reach the sector (margin 1.58), but
    # the search starts from its variables, which move d by ~1e-6 and leave so narrow a
    # sector; InfeasibleError was raised although a point inside had been found
    s = lapform.load_scenario("paper-six")
    g = design_gains(s.position_laplacian, bound=4, damping=1e-9)
    assert_verified(g, s.position_laplacian, 4)
    lam = np.linalg.eigvals(g.d[2:, None] * np.asarray(s.position_laplacian)[2:, 2:])
    assert np.max(np.abs(lam.imag) / lam.real) <= 1e-9
    assert any("moved into the sector" in note for note in g.notes)


def test_derivatives_of_numerically_dependent_eigenvectors_are_refused():
    # a matrix whose eigenvectors are dependent to the last bit: the derivatives
    # (X⁻¹)ᵀ ∘ (A X) are not finite; they must not reach the LP or BFGS as NaN
    import warnings

    from lapform.gains import _bfgs
    from lapform.gains._region import Region
    from lapform.gains._spectrum import eig_gradients

    a = np.array([[1.0, 1e300], [0.0, 1.0]], dtype=complex)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(np.linalg.LinAlgError, match="numerically singular"):
            eig_gradients(a, np.ones(2, dtype=complex))
        f = _bfgs.Objective(a, 2.0, Region(), max_evals=10, deadline=np.inf)
        neg_v, neg_g, value, _ = f.evaluate(f.x_of(np.ones(2, dtype=complex)))
    assert neg_v == np.inf and np.all(neg_g == 0)
    assert value == pytest.approx(1.0)  # the eigenvalues themselves stand


@pytest.mark.parametrize("c", [0.1, 0.03, 1e-3])
def test_narrow_sectors_are_reached_from_the_design_without_them(l2, c):
    # the six robots' design leaves these sectors (its damping is 1.07); the search
    # inside them started from off-sector points and found none at c = 0.1 (and raised
    # "no D ... puts every eigenvalue in the damping sector"), though one at c = 0.01
    # lies inside it. Gauss-Newton steps from the design without the sector now give
    # the search a start inside it, and where they fail (c = 1e-3 with some builds of
    # LAPACK, whose rounding gives another design without the sector) the
    # real-spectrum construction does
    g = design_gains(l2, bound=4, seed=0, damping=c)
    assert_verified(g, l2, 4)
    lam = gain_spectrum(l2, g)
    assert np.max(np.abs(lam.imag) / lam.real) <= c * (1 + 1e-9)
    assert any(
        "moved into the sector" in note or "real-spectrum Ballantine design raised" in note
        for note in g.notes
    )
    assert g.margin >= g.candidates["ballantine-real"] > 0


def test_the_real_spectrum_construction_meets_any_sector(l2):
    # Ballantine's theorem: some D makes every eigenvalue of D L_ff positive real, so
    # a construction meets sectors the others miss (none lies in c = 0.5), however narrow
    for c in (0.5, 1e-6):
        g = design_gains(l2, bound=4, method="ballantine", damping=c)
        assert g.method == "ballantine-real"
        assert_verified(g, l2, 4)
        lam = gain_spectrum(l2, g)
        assert np.max(np.abs(lam.imag) / lam.real) <= c
    # it is made only for a sector, so designs without one do not change
    assert "ballantine-real" not in design_gains(l2, bound=4, method="ballantine").candidates


def _seeded_team(n, seed=0):
    # a seeded team with cycles, as in analysis/bench_gains.py
    rng = np.random.default_rng([seed, n])
    edges = lapform.random_two_rooted(n, extra=n, seed=rng)
    xi = rng.standard_normal(n) + 1j * rng.standard_normal(n)
    return design_weights(edges, xi, leaders=(0, 1))


def test_sectors_the_search_missed_are_met_on_a_30_robot_team():
    # a seeded 30-robot team with cycles (as in analysis/bench_gains.py): every sector
    # below its design's own damping (about 1) raised "found no D ... in the damping
    # sector" before the real-spectrum construction
    lap = _seeded_team(30)
    for c in (0.3, 0.01):
        g = design_gains(lap, bound=10, seed=0, damping=c)
        assert_verified(g, lap, 10)
        lam = gain_spectrum(lap, g)
        assert np.max(np.abs(lam.imag) / lam.real) <= c * (1 + 1e-9)


def test_sector_restore_moves_a_stable_design_into_the_sector(l2):
    from lapform.gains._slp import sector_restore

    a, f, _ = lapform.follower_block(l2)
    d0 = design_gains(l2, bound=4, seed=0, **NOMINAL).d[f]
    lam0 = np.linalg.eigvals(d0[:, None] * a)
    assert np.max(np.abs(lam0.imag) / lam0.real) > 1
    d, ratio, evals = sector_restore(a, 4.0, d0, 0.01, max_evals=60)
    lam = np.linalg.eigvals(d[:, None] * a)
    assert lam.real.min() > 0 and np.abs(d).max() <= 4 * (1 + 1e-12)
    assert ratio == pytest.approx(np.max(np.abs(lam.imag) / lam.real), rel=1e-9)
    assert ratio <= 0.005 and evals <= 60
    # a count stops it, and what it returns is still the ratio of the point it returns
    d1, r1, e1 = sector_restore(a, 4.0, d0, 0.01, max_evals=2)
    lam1 = np.linalg.eigvals(d1[:, None] * a)
    assert e1 <= 2 and r1 == pytest.approx(np.max(np.abs(lam1.imag) / lam1.real), rel=1e-9)


def _edge_distances(lam, c):
    # the signed distances of each eigenvalue to the edges of |Im λ| <= c·Re λ
    psi = np.pi / 2 - np.arctan(c)
    return np.concatenate([(np.exp(1j * psi) * lam).real, (np.exp(-1j * psi) * lam).real])


@pytest.fixture(scope="module")
def team():
    """The seeded 30-robot team, its L_ff and its design without a region."""
    lap = _seeded_team(30)
    a, f, _ = lapform.follower_block(lap)
    return lap, a, design_gains(lap, bound=10, seed=0, **NOMINAL).d[f]


class TestSectorEntry:
    """BFGS on the spectrum's distance to a sector's edges, where nothing else enters it."""

    def test_it_moves_towards_a_sector_the_design_leaves(self, team):
        # what the search guarantees: the best point it saw (never worse than its start),
        # its claim recomputed, and inside the sector whenever that claim is positive;
        # whether it ends a hair inside or outside the edge is a matter of the CPU's
        # rounding along its route, so it is not asserted
        from lapform.gains._bfgs import sector_entry

        _, a, d0 = team
        lam0 = np.linalg.eigvals(d0[:, None] * a)
        assert np.max(np.abs(lam0.imag) / lam0.real) > 2  # the design leaves c = 0.5
        start = _edge_distances(lam0, 0.5).min() * (10.0 / np.abs(d0).max())
        d, dist, f = sector_entry(a, 10.0, d0, 0.5, evals=400, deadline=np.inf)
        lam = np.linalg.eigvals(d[:, None] * a)
        # its claim recomputed: the least distance to the edges
        assert dist == pytest.approx(_edge_distances(lam, 0.5).min(), rel=1e-6, abs=1e-9)
        # far better than the start (which lies well outside), and inside when positive
        assert dist >= start and dist > 0.01 * start
        if dist > 0:
            assert lam.real.min() > 0 and np.max(np.abs(lam.imag) / lam.real) <= 0.5
        # scaled to the bound (the sector does not change with scale), within the count
        assert np.abs(d).max() == pytest.approx(10.0, rel=1e-12)
        assert f.evals <= 400

    def test_the_count_stops_it_and_the_result_is_its_best_point(self, team):
        from lapform.gains._bfgs import sector_entry

        _, a, d0 = team
        d, dist, f = sector_entry(a, 10.0, d0, 0.5, evals=8, deadline=np.inf)
        lam = np.linalg.eigvals(d[:, None] * a)
        assert f.evals <= 8
        assert dist == pytest.approx(_edge_distances(lam, 0.5).min(), rel=1e-9)
        # the start itself is among the points it saw
        scale = 10.0 / np.abs(d0).max()
        start = _edge_distances(np.linalg.eigvals(d0[:, None] * a), 0.5).min() * scale
        assert dist >= start

    def test_threads_give_what_one_thread_gives(self, team):
        from lapform.gains import _bfgs

        _, a, d0 = team
        jobs = [
            (d0, _bfgs.ENTRY_TEMPERATURES),
            (np.full(a.shape[0], 10 + 0j), _bfgs.ENTRY_HOT_TEMPERATURES),
        ]
        one = _bfgs.sector_entries(a, 10.0, jobs, 0.5, evals=120, deadline=np.inf, workers=1)
        two = _bfgs.sector_entries(a, 10.0, jobs, 0.5, evals=120, deadline=np.inf, workers=2)
        for (d1, v1, f1), (d2, v2, f2) in zip(one, two, strict=True):
            assert np.array_equal(d1, d2) and v1 == v2 and f1.evals == f2.evals

    def test_it_leads_the_design_where_no_real_spectrum_start_exists(self, team, monkeypatch):
        # with the real-spectrum construction withheld (as above 64 followers), the
        # 30-robot team's sector c = 0.3 is reached only through the entry
        from lapform.gains import _ballantine

        lap = team[0]
        monkeypatch.setattr(_ballantine, "REAL_MAX_FOLLOWERS", 0)
        g = design_gains(lap, bound=10, seed=0, damping=0.3)
        assert_verified(g, lap, 10)
        assert "ballantine-real" not in g.candidates
        lam = gain_spectrum(lap, g)
        assert np.max(np.abs(lam.imag) / lam.real) <= 0.3 * (1 + 1e-9)
        assert any("brought into the sector by BFGS" in note for note in g.notes)

    def test_a_120_robot_team_meets_a_unit_sector(self):
        # its block of 93 followers is above the real-spectrum construction's 64: the
        # design refused c = 1 (closest ratio 5.2) before the entry existed
        lap = _seeded_team(120)
        g = design_gains(lap, bound=10, seed=0, damping=1.0)
        assert_verified(g, lap, 10)
        lam = gain_spectrum(lap, g)
        assert np.max(np.abs(lam.imag) / lam.real) <= 1.0 * (1 + 1e-9)
        assert g.damping <= 1.0 * (1 + 1e-9)


class _UphillObjective:
    """f = |x − 1|² with the gradient's sign flipped: every line search fails."""

    adaptive_steps = True

    def __init__(self, k):
        self.k = k
        self.evals = 0
        self.accepted = []  # points evaluated outside a line search (start, kicks)
        self.at = []  # the evaluation counts at which they were

    def value_and_gradient(self, x):
        return float(np.sum((x - 1.0) ** 2)), -2.0 * (x - 1.0)

    def __call__(self, x, *, lazy=False):
        self.evals += 1
        if not lazy:
            self.accepted.append(x.copy())
            self.at.append(self.evals)
        return self.value_and_gradient(x)

    def changed(self, x):
        """As Objective: the objective never updates itself."""
        return False


class _BowlObjective(_UphillObjective):
    """f = 1 + Σ w_i (x_i − 1)², w from 1 to 10⁴, with its true gradient."""

    def value_and_gradient(self, x):
        w = np.logspace(0, 4, x.size)
        return 1.0 + float(w @ (x - 1.0) ** 2), 2.0 * w * (x - 1.0)


class TestLineSearch:
    @pytest.mark.parametrize("k", [20, 40])
    def test_a_stalled_run_is_kicked_on_large_blocks_only(self, monkeypatch, k):
        from lapform.gains import _bfgs

        # every STALL_ITERATIONS accepted steps count as a stall
        monkeypatch.setattr(_bfgs, "STALL_RTOL", np.inf)
        f = _BowlObjective(k)
        x = _bfgs.bfgs(f, np.zeros(2 * k), 600)
        if k < _bfgs.ADAPTIVE_MIN_FOLLOWERS:
            assert len(f.accepted) == 1  # only the start: no kicks
            return
        # kicks of about KICK, each after at least STALL_ITERATIONS accepted steps
        # (each one evaluation or more), and the best point kept
        assert len(f.accepted) >= 3
        assert np.all(np.diff(f.at) >= _bfgs.STALL_ITERATIONS + 1)
        values = [f.value_and_gradient(p)[0] for p in f.accepted]
        assert f.value_and_gradient(x)[0] <= min(values[1:])

    @pytest.mark.parametrize("k", [20, 40])
    def test_a_failed_line_search_kicks_on_large_blocks_only(self, k):
        from lapform.gains import _bfgs

        f = _UphillObjective(k)
        x0 = np.zeros(2 * k)
        x = _bfgs.bfgs(f, x0, 400)
        if k < _bfgs.ADAPTIVE_MIN_FOLLOWERS:
            # the start and 30 bisections, then the search gives up
            assert f.evals == 31 and len(f.accepted) == 1 and np.array_equal(x, x0)
            return
        # the count is spent: kicks of KICK about the last point, each followed by a
        # failed line search of 30 trials, until the count runs out mid-search
        assert f.evals == 400
        kicks = np.diff(np.array(f.accepted), axis=0)
        assert len(kicks) == 12
        assert 0.5 * _bfgs.KICK < np.std(kicks) < 2 * _bfgs.KICK
        # the best point it moved to, not the last
        values = [f.value_and_gradient(p)[0] for p in f.accepted]
        assert np.array_equal(x, f.accepted[int(np.argmin(values))])
        assert np.array_equal(x, _bfgs.bfgs(_UphillObjective(k), x0, 400))

    def test_an_objective_may_keep_the_plain_search(self):
        # the sector entry does (its BFGS measured better without the kicks)
        from lapform.gains import _bfgs

        assert _bfgs.SectorObjective.adaptive_steps is False
        f = _UphillObjective(40)
        f.adaptive_steps = False
        _bfgs.bfgs(f, np.zeros(80), 400)
        assert f.evals == 31 and len(f.accepted) == 1

    def test_kicks_stop_at_their_limit(self):
        from lapform.gains import _bfgs

        f = _UphillObjective(40)
        _bfgs.bfgs(f, np.zeros(80), 10_000)
        m = _bfgs.MAX_KICKS
        assert len(f.accepted) == m + 1
        assert f.evals == 1 + 30 * (m + 1) + m

    def test_the_adaptive_search_keeps_to_the_count(self):
        # a 40-follower block: the first trial follows the last accepted step, and the
        # run ends on the count, at a point no worse than its start
        from lapform.gains import _bfgs
        from lapform.gains._region import Region

        a = _random_block(40, 6)
        f = _bfgs.Objective(a, 10.0, Region(), max_evals=10_000, deadline=np.inf)
        f.tau, f.rel = 0.05, 0.02
        x0 = f.x_of(10.0 * np.exp(-1j * np.angle(np.diagonal(a))))
        start = f.evaluate(x0)[0]
        x = _bfgs.bfgs(f, x0, 300)
        assert f.evals == 300
        assert f.evaluate(x)[0] <= start
        assert f.best_value >= f.evaluate(x0)[2]


class TestSelectedEigenvectors:
    """The polish's derivatives from the chosen eigenvalues' own eigenvectors."""

    @staticmethod
    def near_defective(k=12, seed=3):
        # S T S⁻¹: a nearly defective pair (1, 1 + 1e-7, coupled by 1) makes the
        # eigenvector matrix ill-conditioned (κ(X) ~ 1e7); λ = 3 stays well-conditioned
        rng = np.random.default_rng(seed)
        lam = np.r_[1.0, 1.0 + 1e-7, 3.0, 4 + 1j, 2 - 2j, 5 + rng.normal(size=k - 5)]
        t = np.diag(lam.astype(complex)) + np.triu(0.3 * rng.normal(size=(k, k)), 1)
        t[0, 1] = 1.0
        s = np.eye(k) + 0.3 * (rng.normal(size=(k, k)) + 1j * rng.normal(size=(k, k)))
        return s @ t @ np.linalg.inv(s)

    def test_eigenvalues_are_numpys(self):
        from lapform.gains import _hessenberg

        a = self.near_defective(30)
        got = _hessenberg.Spectrum(a).eigenvalues
        want = np.linalg.eigvals(a)
        assert (
            np.abs(np.sort_complex(got) - np.sort_complex(want)).max() < 1e-12 * np.abs(want).max()
        )

    def test_non_finite_entries_raise_as_numpys_eig_does(self):
        # zhseqr reports no convergence (its tests on NaN all fail), so evaluate returns
        # inf, as for numpy's eig, rather than NaN eigenvalues
        from lapform.gains import _hessenberg

        a = self.near_defective()
        a[3, 4] = np.nan
        for solve in (np.linalg.eig, _hessenberg.Spectrum):
            with pytest.raises(np.linalg.LinAlgError):
                solve(a)

    def test_derivatives_are_accurate_where_x_is_ill_conditioned(self):
        # a seeded 43-follower block at D = 10·I, whose eigenvector matrix has κ(X) ~
        # 1e12: the rows of X⁻¹ put an error of 2e-5 to 1e-4 into the derivatives of the
        # four lowest eigenvalues (κ(λ_j) = 5-14); their own vectors, 1e-14 to 1e-13.
        # Reference: eigenvectors of M and Mᴴ in ball arithmetic (python-flint)
        import flint

        from lapform.gains import _hessenberg
        from lapform.graph import strong_blocks

        rng = np.random.default_rng([0, 60])
        edges = lapform.random_two_rooted(60, extra=60, seed=rng)
        xi = rng.standard_normal(60) + 1j * rng.standard_normal(60)
        lff = np.asarray(lapform.design_weights(edges, xi).dense())[2:, 2:]
        block = max(strong_blocks(sp.csr_array(lff))[2], key=len)
        a = 10 * lff[np.ix_(block, block)]
        k = a.shape[0]
        assert k >= 40 and np.linalg.cond(np.linalg.eig(a)[1]) > 1e10
        spec = _hessenberg.Spectrum(a)
        pick = np.zeros(k, dtype=bool)
        pick[np.argsort(spec.eigenvalues.real)[:4]] = True
        chosen = _hessenberg.gradients(a, *spec.vectors(pick))

        def balls(mat):
            return flint.acb_mat([[flint.acb(v.real, v.imag) for v in row] for row in mat])

        old = flint.ctx.prec
        try:
            for prec in (200, 300, 600, 1000):  # until the enclosures isolate every λ
                flint.ctx.prec = prec
                try:
                    lam, right = balls(a).eig(right=True)
                    lam_h, left = balls(a.conj().T).eig(right=True)  # y: Mᴴy = λ̄y
                    break
                except ValueError:
                    continue
            else:
                pytest.fail("python-flint could not isolate the eigenvalues")
            mx = balls(a) * right
            for c, lam_c in enumerate(spec.eigenvalues[pick]):
                j = int(np.argmin([abs(complex(v.mid()) - lam_c) for v in lam]))
                jh = int(np.argmin([abs(complex(v.mid()) - np.conj(lam_c)) for v in lam_h]))
                y = [left[i, jh].conjugate() for i in range(k)]
                yx = sum((y[i] * right[i, j] for i in range(k)), flint.acb(0))
                ref = np.array([complex((y[i] * mx[i, j] / yx).mid()) for i in range(k)])
                assert np.abs(chosen[:, c] - ref).max() < 1e-10 * np.abs(ref).max()
        finally:
            flint.ctx.prec = old

    def test_objective_gradient_agrees_with_numpys_eigenvectors(self):
        # the same V and, where X is well-conditioned, the same ∇V through either path
        from lapform.gains import _bfgs
        from lapform.gains._region import Region

        rng = np.random.default_rng(5)
        a = rng.normal(size=(40, 40)) + 1j * rng.normal(size=(40, 40))
        for region in (Region(), Region(delay=0.01, damping=3.0)):
            f = _bfgs.Objective(a, 10.0, region, max_evals=10, deadline=np.inf)
            f.tau = f.rel = 0.004
            x = np.r_[np.full(40, 1.2), 2 * np.pi * rng.random(40)]
            plain = f.evaluate(x)
            f.selected = True
            chosen = f.evaluate(x)
            assert chosen[0] == pytest.approx(plain[0], rel=1e-12)
            assert chosen[2] == pytest.approx(plain[2], rel=1e-12)
            err = np.abs(chosen[1] - plain[1]).max() / np.abs(plain[1]).max()
            assert err < 1e-8

    def test_the_polish_uses_them(self, monkeypatch):
        from lapform.gains import _hessenberg

        built = []
        real = _hessenberg.Spectrum

        def counting(m):
            built.append(m.shape[0])
            return real(m)

        monkeypatch.setattr(_hessenberg, "Spectrum", counting)
        rng = np.random.default_rng(11)
        edges = lapform.random_two_rooted(44, extra=44, seed=rng)
        lap = lapform.design_weights(edges, rng.normal(size=44) + 1j * rng.normal(size=44))
        # the nominal polish (the robust objective needs every mode's left vectors)
        g = design_gains(lap, method="nlp", effort=400, time_budget=None, **NOMINAL)
        assert g.margin > 0 and len(built) > 50 and min(built) >= 32

    def test_failed_inverse_iteration_steps_back(self, monkeypatch):
        # no vectors: the value stands and the line search is told to step back (as
        # numpy's eig path does where X is numerically singular)
        from lapform.gains import _bfgs, _hessenberg
        from lapform.gains._region import Region

        monkeypatch.setattr(_hessenberg.Spectrum, "vectors", lambda self, select: None)
        rng = np.random.default_rng(2)
        a = rng.normal(size=(40, 40)) + 1j * rng.normal(size=(40, 40))
        f = _bfgs.Objective(a, 10.0, Region(), max_evals=10, deadline=np.inf)
        f.tau, f.selected = 0.01, True
        x = np.r_[np.full(40, 1.2), np.zeros(40)]
        neg_v, neg_g, value, _ = f.evaluate(x)
        assert neg_v == np.inf and not neg_g.any()
        assert value == pytest.approx(np.linalg.eigvals(f.d_of(x)[:, None] * a).real.min())

    def test_lazy_gradient_is_the_eager_one(self, monkeypatch):
        # the line search asks for a trial's gradient only after its value passes: the
        # deferred gradient is the eager one bit for bit, and a failed inverse iteration
        # still reads as −V = inf
        from lapform.gains import _bfgs, _hessenberg
        from lapform.gains._region import Region

        rng = np.random.default_rng(4)
        a = rng.normal(size=(40, 40)) + 1j * rng.normal(size=(40, 40))
        for region in (Region(), Region(delay=0.01, damping=3.0)):
            f = _bfgs.Objective(a, 10.0, region, max_evals=10, deadline=np.inf)
            f.tau, f.rel, f.selected = 0.05, 0.004, True
            x = np.r_[np.full(40, 1.1), 2 * np.pi * rng.random(40)]
            eager = f.evaluate(x)
            neg_v, pending, value, _ = f.evaluate(x, lazy=True)
            assert callable(pending) and neg_v == eager[0] and value == eager[2]
            fn, gn = _bfgs.resolve(neg_v, pending)
            assert fn == eager[0] and np.array_equal(gn, eager[1])
        monkeypatch.setattr(_hessenberg.Spectrum, "vectors", lambda self, select: None)
        neg_v, pending, _, _ = f.evaluate(x, lazy=True)
        assert np.isfinite(neg_v) and _bfgs.resolve(neg_v, pending)[0] == np.inf

    @pytest.mark.parametrize("workers", [1, 2])
    def test_lazy_line_search_changes_no_bit(self, monkeypatch, workers):
        # BFGS with gradients computed only for the trials that pass the sufficient
        # decrease ends where the eager search ends, and computes far fewer vectors
        from concurrent.futures import ThreadPoolExecutor

        from lapform.gains import _bfgs, _hessenberg
        from lapform.gains._region import Region

        rng = np.random.default_rng(8)
        a = rng.normal(size=(36, 36)) + 1j * rng.normal(size=(36, 36))
        x0 = np.r_[np.full(36, 0.6), 2 * np.pi * rng.random(36)]
        calls = []
        real_vectors = _hessenberg.Spectrum.vectors

        def counting(self, select):
            calls.append(1)
            return real_vectors(self, select)

        monkeypatch.setattr(_hessenberg.Spectrum, "vectors", counting)

        def run(lazy):
            f = _bfgs.Objective(a, 10.0, Region(), max_evals=400, deadline=np.inf)
            f.tau, f.rel, f.selected = 0.02, 0.004, True
            if not lazy:
                eager = f.evaluate
                f.evaluate = lambda x, lazy=False: eager(x)
            calls.clear()
            pool = ThreadPoolExecutor(2) if workers > 1 else None
            try:
                x = _bfgs.bfgs(f, x0, 150, pool, workers - 1)
            finally:
                if pool is not None:
                    pool.shutdown()
            return x, f.best_value, f.evals, len(calls)

        x_lazy, v_lazy, evals_lazy, vec_lazy = run(True)
        x_eager, v_eager, evals_eager, vec_eager = run(False)
        assert np.array_equal(x_lazy, x_eager) and v_lazy == v_eager
        assert evals_lazy == evals_eager == 150
        assert vec_eager >= 150 and vec_lazy < 0.6 * evals_lazy


@pytest.mark.parametrize("k", [40, 70])
def test_random_starts_centre_on_the_conjugate_phase_only_on_large_blocks(k):
    from lapform.gains import _nlp

    a = _random_block(k, 5)
    starts = _nlp._random_starts(a, 10.0, 6, np.random.default_rng(3))
    again = _nlp._random_starts(a, 10.0, 6, np.random.default_rng(3))
    assert len(starts) == 6
    assert all(np.array_equal(s, t) for s, t in zip(starts, again, strict=True))
    for s in starts:
        assert np.allclose(np.abs(s), 5.0, rtol=1e-14)
    # mean resultant length of arg(d_i L_ii): exp(-σ²/2) = 0.88 for phases spread
    # σ = 0.5 about the conjugate phase, about 1/sqrt(6k) for uniform ones
    rotated = np.concatenate([s * np.diagonal(a) for s in starts])
    resultant = abs(np.mean(rotated / np.abs(rotated)))
    if k >= _nlp.CENTRED_MIN_FOLLOWERS:
        assert resultant == pytest.approx(np.exp(-(_nlp.CENTRED_SPREAD**2) / 2), abs=0.05)
    else:
        assert resultant < 0.15


_NOT_A_LAPLACIAN_CALLS = {
    "design_gains": lambda m, d: lapform.design_gains(m, bound=4),
    "sparse design_gains": lambda m, d: lapform.design_gains(sp.csr_array(m), bound=4),
    "deployment_limits": lambda m, d: lapform.deployment_limits(m, d),
    "formation_margin": lambda m, d: lapform.formation_margin(m, d),
    "FormationSystem": lambda m, d: lapform.FormationSystem(m, d, np.zeros((6, 6))),
}


@pytest.mark.parametrize("call", _NOT_A_LAPLACIAN_CALLS.values(), ids=_NOT_A_LAPLACIAN_CALLS)
def test_a_matrix_whose_rows_do_not_sum_to_zero_is_not_a_laplacian(call):
    build = lapform.build_system("paper-six")
    lap, d = np.asarray(build.laplacian.dense()), np.asarray(build.gains)
    bad = lap.copy()
    bad[3, 3] += 1e-6  # L·1 = 0 broken far above rounding (1e-8 of the largest entry)
    with pytest.raises(lapform.InputError, match=r"row 3 of L does not sum to zero.*L\[3,3\]"):
        call(bad, d)
    call(lap, d)  # the Laplacian itself passes
    near = lap.copy()
    near[3, 3] *= 1 + 1e-12  # rounding of the diagonal is not an error
    call(near, d)


def test_a_stable_but_slow_design_says_how_slow():
    # follower 2 hears the leaders with weights of 1e-6: its best eigenvalue is
    # bound·2e-6 (closed form), while follower 3's is bound·2, so the team settles a
    # million times slower than its median mode
    lap = np.array(
        [[0, 0, 0, 0], [0, 0, 0, 0], [-1e-6, -1e-6, 2e-6, 0], [-1, 0, -1, 2]], dtype=complex
    )
    g = design_gains(lap, bound=10)
    assert g.margin == pytest.approx(2e-5, rel=1e-12)
    slow = [n for n in g.notes if n.startswith("slow:")]
    assert len(slow) == 1
    median = float(np.median(np.abs(g.eigenvalues)))
    assert f"is {g.margin / median:.1g} of the median |λ| ({median:.3g})" in slow[0]
    assert f"in about {4 / g.margin:.3g} s against {4 / median:.3g} s" in slow[0]
    # a design whose margin is a fair share of its spectrum gets no such note
    paper = design_gains(lapform.load_scenario("paper-six").position_laplacian, bound=4)
    assert g.margin < 1e-3 * median and not any(n.startswith("slow:") for n in paper.notes)
