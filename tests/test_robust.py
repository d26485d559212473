"""The robust margin: what a gain design keeps under relative gain errors and saturation."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import lapform
from lapform import InputError, robust_margin
from lapform.gains import _robust


def _team(n, seed=0, extra=None):
    rng = np.random.default_rng([seed, n])
    edges = lapform.random_two_rooted(n, extra=n if extra is None else extra, seed=rng)
    xi = rng.standard_normal(n) + 1j * rng.standard_normal(n)
    return lapform.design_weights(edges, xi, leaders=(0, 1))


def _loop(lap, d):
    a, f, _ = lapform.follower_block(lap)
    d = np.asarray(getattr(d, "d", d), dtype=complex)
    return (d[f] if d.size == f.size + 2 else d)[:, None] * a, f


def _margin(m):
    return float(np.linalg.eigvals(m).real.min())


@pytest.fixture(scope="module")
def paper():
    s = lapform.load_scenario("paper-six")
    return s.position_laplacian, s.gains


class TestArguments:
    @pytest.mark.parametrize("bad", [-0.1, 1.0, 2, math.nan, math.inf, "0.1", True, 1j])
    def test_relative_error_outside_its_range_is_refused_by_name(self, paper, bad):
        lap, d = paper
        with pytest.raises(InputError, match=r"relative_error .*\[0, 1\)"):
            robust_margin(lap, d, relative_error=bad)
        with pytest.raises(InputError, match=r"relative_error .*\[0, 1\)"):
            lapform.design_gains(lap, bound=4, relative_error=bad)

    @pytest.mark.parametrize("bad", [0, -1, 1.5, math.nan, "x", False])
    def test_min_scaling_outside_its_range_is_refused_by_name(self, paper, bad):
        lap, d = paper
        with pytest.raises(InputError, match=r"min_scaling .*\(0, 1\]"):
            robust_margin(lap, d, min_scaling=bad)
        with pytest.raises(InputError, match=r"min_scaling .*\(0, 1\]"):
            lapform.design_gains(lap, bound=4, min_scaling=bad)

    def test_gains_of_another_length_are_refused(self, paper):
        lap, _ = paper
        with pytest.raises(InputError, match="gains"):
            robust_margin(lap, [1, 2, 3])


class TestPaperSix:
    def test_the_papers_gains(self, paper):
        lap, d = paper
        r = robust_margin(lap, d, relative_error=1e-2, min_scaling=0.1)
        m, _ = _loop(lap, d)
        assert r.margin == pytest.approx(_margin(m), rel=1e-12)
        assert r.lower_bound <= r.worst <= r.uniform <= r.margin
        # well-conditioned modes (c_k about 2): first order is within 1 % here
        assert abs(r.worst - r.first_order) <= 1e-2 * r.margin
        # the error it reports attains its worst case, and is admissible
        delta = r.worst_error[2:]
        assert np.all(np.abs(delta) <= 1e-2 * (1 + 1e-12))
        assert _margin((1 + delta)[:, None] * m) == pytest.approx(r.worst, rel=1e-9, abs=1e-12)
        # D2 is not robust to saturation: the scaling found destabilises it, recomputed
        s = r.worst_scaling[2:]
        assert np.all((s >= 0.1) & (s <= 1))
        assert _margin(s[:, None] * m) == pytest.approx(r.scaled_worst, rel=1e-9, abs=1e-12)
        assert r.scaled_worst < 0 and r.fragile and not r.ok
        assert "FRAGILE" in r.summary() and "saturation" in r.summary()

    def test_no_error_and_no_saturation_leave_the_margin(self, paper):
        lap, d = paper
        r = robust_margin(lap, d, relative_error=0, min_scaling=1)
        assert r.worst == pytest.approx(r.margin) and r.uniform == pytest.approx(r.margin)
        assert r.scaled_worst == pytest.approx(r.margin)
        assert r.ok and r.kept == pytest.approx(1.0)

    def test_to_dict_is_json_safe(self, paper):
        import json

        lap, d = paper
        r = robust_margin(lap, d)
        back = json.loads(json.dumps(r.to_dict(), allow_nan=False))
        assert back["fragile"] is r.fragile and len(back["worst_error"]) == 6


class TestBounds:
    def test_a_normal_loop_gets_the_exact_bound(self):
        # M diagonal: κ = 1, so relative Bauer-Fike gives min Re λ − ε|λ|, which the
        # uniform error attains: the bound is tight
        lam = np.array([1 + 1j, 2.0, 3 - 2j])
        m = np.diag(lam)
        x = np.eye(3, dtype=complex)
        low = _robust.bauer_fike_bound(m, 0.05, lam, x)
        exact = float(np.min(lam.real - 0.05 * np.abs(lam)))
        assert low == pytest.approx(exact, rel=1e-8) and low <= exact

    def test_single_followers_are_exact(self):
        # a chain of single followers: L_ff triangular, each eigenvalue d_i·a_ii on its own
        lap = lapform.design_weights(
            [(0, 2), (1, 2), (0, 3), (2, 3), (1, 4), (3, 4)], [0, 1, 2j, 1 + 2j, 3], leaders=(0, 1)
        )
        d = [1, 1, 2 - 1j, 0.5j, 3]
        r = robust_margin(lap, d, relative_error=0.1, min_scaling=0.2)
        m, _ = _loop(lap, d)
        lam = np.diagonal(m)
        assert r.worst == pytest.approx(float(np.min(lam.real - 0.1 * np.abs(lam))))
        assert r.lower_bound == pytest.approx(r.worst)
        if lam.real.min() > 0:
            assert r.scaled_worst == pytest.approx(0.2 * lam.real.min())

    @settings(max_examples=12)
    @given(
        seed=st.integers(0, 10_000), n=st.integers(5, 14), eps=st.sampled_from([1e-3, 1e-2, 5e-2])
    )
    def test_the_lower_bound_is_never_above_an_attained_error(self, seed, n, eps):
        # the rigorous bound against every perturbation the test itself draws
        lap = _team(n, seed)
        g = lapform.design_gains(lap, method="ballantine", bound=5)
        r = robust_margin(lap, g, relative_error=eps, min_scaling=1, draws=10, seed=seed)
        m, _ = _loop(lap, g)
        rng = np.random.default_rng(seed)
        k = m.shape[0]
        radii = eps * rng.uniform(0, 1, size=(40, k)) ** 0.5
        deltas = radii * np.exp(2j * np.pi * rng.random((40, k)))
        deltas[0] = r.worst_error[2:]
        attained = np.linalg.eigvals((1 + deltas)[:, :, None] * m[None]).real.min(axis=1)
        assert r.lower_bound <= attained.min() + 1e-12 * abs(r.margin)
        assert r.worst <= attained[0] + 1e-9 * abs(r.margin)
        assert r.lower_bound <= r.worst <= r.uniform <= r.margin + 1e-12
        assert 1 - 1e-9 <= r.structured_condition.min()
        assert np.all(r.structured_condition <= r.condition * (1 + 1e-9))

    def test_the_saturation_certificate_holds_for_every_scaling_drawn(self):
        # plain Ballantine on the paper's five-robot team: a diagonal Lyapunov matrix,
        # when the SDP finds one, bounds every scaled loop from below
        for seed in range(6):
            lap = _team(8, seed, extra=4)
            g = lapform.design_gains(lap, method="ballantine", bound=2)
            r = robust_margin(lap, g, relative_error=0, min_scaling=0.3, draws=10)
            if r.scaled_lower_bound is None:
                continue
            m, _ = _loop(lap, g)
            rng = np.random.default_rng(seed)
            s = rng.uniform(0.3, 1, size=(200, m.shape[0]))
            s[:50] = np.where(s[:50] < 0.65, 0.3, 1.0)
            scaled = np.linalg.eigvals(s[:, :, None] * m[None]).real.min(axis=1)
            assert r.scaled_lower_bound > 0
            assert r.scaled_lower_bound <= scaled.min() + 1e-12
            assert r.scaled_lower_bound <= r.scaled_worst
            return
        pytest.skip("no diagonally stable design among the seeded teams")

    def test_lyapunov_bound_holds_for_attained_errors(self):
        lap = _team(12, 3)
        g = lapform.design_gains(lap, method="ballantine", bound=5)
        m, _ = _loop(lap, g)
        low = _robust.lyapunov_bound(m, 1e-3)
        worst, _ = _robust.worst_error(m, 1e-3, modes=3, iterations=8, draws=20, rng=None)
        assert low <= worst

    @pytest.mark.parametrize("eps", [1e-3, 1e-2])
    def test_riccati_bound_holds_for_attained_errors(self, eps):
        # on an optimised (near-defective) design, where the first-order estimate and
        # Bauer-Fike say little, the bound still holds for every perturbation drawn
        lap = _team(12, 3)
        g = lapform.design_gains(lap, bound=5, relative_error=0, min_scaling=1)
        m, _ = _loop(lap, g)
        bound, p, s = _robust.riccati_data(m, eps)
        worst, delta = _robust.worst_error(m, eps, modes=3, iterations=8, draws=20, rng=None)
        rng = np.random.default_rng(1)
        k = m.shape[0]
        deltas = eps * rng.uniform(0, 1, size=(200, k)) ** 0.5
        deltas = deltas * np.exp(2j * np.pi * rng.random((200, k)))
        deltas[0] = delta
        attained = np.linalg.eigvals((1 + deltas)[:, :, None] * m[None]).real.min(axis=1)
        assert bound <= min(attained.min(), worst) + 1e-12
        if bound > -np.inf:
            # the matrix and scaling returned prove the bound again
            ms = m / s[:, None] * s[None, :]
            assert _robust._young_gamma(ms, p, eps, (1.0,))[0] == pytest.approx(bound)
            assert np.all(s > 0)


class TestRobustObjective:
    @pytest.mark.parametrize("scalings", [0, 1])
    @pytest.mark.parametrize("region", [None, {"delay": 0.05, "sample_period": 0.02}])
    def test_its_gradient_matches_finite_differences(self, scalings, region):
        from lapform.gains._bfgs import RobustObjective
        from lapform.gains._region import as_region

        rng = np.random.default_rng(7)
        k = 7
        a = rng.standard_normal((k, k)) + 1j * rng.standard_normal((k, k))
        f = RobustObjective(
            a,
            3.0,
            as_region(region),
            max_evals=10**6,
            deadline=math.inf,
            relative_error=0.03,
            min_scaling=0.1,
            scalings=[rng.uniform(0.1, 1, k) for _ in range(scalings)],
        )
        f.tau, f.rel, f.scale = 0.3, 0.3, 1.0
        x = rng.standard_normal(2 * k)
        _, g = f(x)
        for _ in range(3):
            dx = rng.standard_normal(2 * k)
            h = 1e-6
            fd = (f(x + h * dx)[0] - f(x - h * dx)[0]) / (2 * h)
            assert fd == pytest.approx(float(g @ dx), rel=1e-5, abs=1e-7)

    def test_its_value_is_the_first_order_worst_case(self):
        from lapform.gains._bfgs import RobustObjective
        from lapform.gains._region import Region

        lap = _team(10, 1)
        a, _, _ = lapform.follower_block(lap)
        d = lapform.design_gains(lap, method="ballantine", bound=5).d[2:]
        f = RobustObjective(a, 5.0, Region(), max_evals=10, deadline=math.inf, relative_error=0.02)
        f(f.x_of(d))
        r = robust_margin(lap, np.r_[1, 1, d], relative_error=0.02, min_scaling=1)
        assert f.best_value == pytest.approx(r.first_order, rel=1e-4)


class TestRobustDesign:
    def test_a_robust_design_reports_what_it_keeps(self):
        lap = _team(12, 2)
        g = lapform.design_gains(lap, bound=10, relative_error=1e-2, min_scaling=1, effort=600)
        assert g.relative_error == 1e-2 and g.min_scaling == 1
        r = g.robust
        assert r is not None and r.relative_error == 1e-2
        assert r.margin == pytest.approx(g.margin, rel=1e-9)
        assert r.worst <= r.margin and r.lower_bound <= r.worst
        # the chosen candidate is the best by the score it was ranked by
        assert g.candidates[g.method] == max(g.candidates.values())
        a, f, _ = lapform.follower_block(lap)
        m = g.d[f][:, None] * a
        assert g.candidates[g.method] == pytest.approx(_robust.robust_score(m, 1e-2, 1.0), rel=1e-9)
        assert any("kept at relative gain error" in n for n in g.notes)
        assert g.to_dict()["robust"]["relative_error"] == 1e-2

    def test_the_default_is_robust_and_zero_error_gives_the_nominal_design(self):
        lap = _team(12, 2)
        a = lapform.design_gains(lap, bound=10, effort=300)
        assert (a.relative_error, a.min_scaling) == (0.01, 0.1)
        assert a.robust is not None and a.robust.min_scaling == 0.1
        assert any("trades nominal margin" in n for n in a.notes)
        b = lapform.design_gains(lap, bound=10, effort=300, relative_error=0, min_scaling=1)
        assert b.robust is None and not b.fragile
        assert (b.relative_error, b.min_scaling) == (0, 1)

    def test_same_seed_same_robust_design(self):
        lap = _team(12, 4)
        kw = {"bound": 10, "relative_error": 1e-2, "min_scaling": 0.2, "effort": 400}
        a = lapform.design_gains(lap, **kw)
        b = lapform.design_gains(lap, **kw)
        assert np.array_equal(a.d, b.d)
        assert a.robust.scaled_worst == b.robust.scaled_worst


class TestDeploymentLimits:
    def test_the_robust_margin_rides_along_when_asked(self, paper):
        lap, d = paper
        plain = lapform.deployment_limits(lap, d)
        assert plain.robust is None and plain.to_dict()["robust"] is None
        lim = lapform.deployment_limits(lap, d, relative_error=1e-2, min_scaling=0.1)
        r = robust_margin(lap, d, relative_error=1e-2, min_scaling=0.1)
        assert lim.robust.worst == r.worst and lim.robust.scaled_worst == r.scaled_worst
        assert "robust margin" in lim.summary() and lim.to_dict()["robust"]["fragile"]

    def test_a_bad_error_is_refused_before_any_work(self, paper):
        lap, d = paper
        with pytest.raises(InputError, match="relative_error"):
            lapform.deployment_limits(lap, d, relative_error=-1)


@pytest.fixture(scope="module")
def cert():
    return lapform.certify(lapform.design("paper-six"), exact=True, relative_error=0.01)


class TestExactProof:
    def test_paper_six_is_proven_robust_and_the_bound_is_attainable(self, cert, paper):
        assert cert.exact_ok
        robust = cert.exact["robust"]
        assert robust["relative_error"] == "1/100"
        claims = [s["claim"] for s in cert.exact["steps"] if s["claim"].startswith("robust")]
        assert len(claims) == 1
        gamma = float(Fraction(robust["bound"]))
        # a proof can never claim more than an admissible error attains
        lap, d = paper
        r = robust_margin(lap, d, relative_error=0.01, min_scaling=1, draws=50)
        assert 0 < gamma <= r.worst

    def test_recheck_reproves_it_and_catches_tampering(self, cert):
        import json

        assert lapform.recheck(cert).ok
        assert any(p.startswith("robust") for p in lapform.recheck(cert).proven)
        tampered = [("relative_error", "1/10"), ("bound", "10"), ("t", "0")]
        if cert.exact["robust"].get("scaling"):
            k = len(cert.exact["robust"]["scaling"])
            tampered += [("scaling", ["1000"] + ["1"] * (k - 1)), ("scaling", ["-1"] * k)]
        for key, value in tampered:
            data = json.loads(json.dumps(cert.exact))
            data["robust"][key] = value
            result = lapform.recheck(data)
            assert not result.ok
            assert any(p.startswith("robust") for p in result.problems)

    def test_it_needs_the_exact_proof_and_a_valid_error(self):
        system = lapform.design("paper-six")
        with pytest.raises(InputError, match="exact=True"):
            lapform.certify(system, relative_error=0.01)
        with pytest.raises(InputError, match=r"relative_error .*\[0, 1\)"):
            lapform.certify(system, exact=True, relative_error=1.5)


def _cli(*args):
    import subprocess
    import sys

    return subprocess.run(
        [sys.executable, "-m", "lapform", *args], capture_output=True, text=True, timeout=300
    )


class TestCommandLine:
    def test_a_fragile_deployment_fails_verification(self):
        r = _cli("certify", "paper-six", "--min-scaling", "0.1")
        assert r.returncode == 1, r.stdout + r.stderr
        assert "fragile" in r.stdout and "saturation" in r.stdout

    @pytest.mark.parametrize(
        ("flag", "value"),
        [("--relative-error", "1.5"), ("--min-scaling", "0"), ("--min-scaling", "nan")],
    )
    def test_a_bad_value_exits_2_without_a_traceback(self, flag, value, tmp_path):
        out = tmp_path / "team.toml"
        r = _cli("design", "paper-six", "-o", str(out), flag, value)
        assert r.returncode == 2 and flag in r.stderr and "Traceback" not in r.stderr
        assert not out.exists()

    def test_the_scenario_keys_reach_the_design(self, tmp_path):
        s = lapform.load_scenario("paper-six")
        text = lapform.scenario.scenario_to_toml(s)
        assert "[gains]" in text
        text = text.replace("[gains]\n", "[gains]\nrelative_error = 0.01\nmin_scaling = 0.2\n", 1)
        path = tmp_path / "robust.toml"
        path.write_text(text, encoding="utf-8")
        loaded = lapform.load_scenario(path)
        assert loaded.gain_options["relative_error"] == 0.01
        assert loaded.gain_options["min_scaling"] == 0.2
        bad = tmp_path / "bad.toml"
        bad.write_text(text.replace("min_scaling = 0.2", "min_scaling = 2"), encoding="utf-8")
        with pytest.raises(InputError, match=r"min_scaling\] must be in \(0, 1\]"):
            lapform.load_scenario(bad)
