"""Certificates: numeric python-control checks, exact proofs, recheck and tampering."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from conftest import two_rooted_graphs
from hypothesis import given, settings
from hypothesis import strategies as st

import lapform
from lapform import FormationSystem, certify, design, recheck


@pytest.fixture(scope="module")
def six_cert():
    return certify(design("paper-six"), exact=True)


def test_paper_six_certifies_numerically_and_exactly(six_cert):
    c = six_cert
    assert c.stable and c.exact_ok and bool(c)
    assert c.formation_margin == pytest.approx(1.0571, abs=1e-4)
    assert c.lyapunov["min_eig_P"] > 0 and c.lyapunov["max_eig_AtP_PA"] < 0
    assert c.lyapunov["residual"] < 1e-8
    assert c.dcgain_error < 1e-9
    assert c.decay_rate == pytest.approx(min(c.formation_margin, c.velocity_margin), rel=1e-9)
    assert all(s["ok"] for s in c.exact["steps"]) and len(c.exact["steps"]) >= 6
    assert "PROVEN EXACTLY" in c.summary()


def test_paper_five_certifies():
    c = certify(design("paper-five"), exact=True)
    assert c.stable and c.exact_ok


def test_flipped_gain_names_the_eigenvalue():
    good = design("paper-six")
    d = good.d.copy()
    d[3] = -d[3]
    bad = FormationSystem(good.laplacian, d, good.H)
    c = certify(bad, exact=True)
    assert not c.stable and not bool(c)
    lam = np.linalg.eigvals(bad.blocks()["D_f"][:, None] * bad.blocks()["L_ff"])
    worst = lam[np.argmin(lam.real)]
    named = [complex(*o["eigenvalue"]) for o in c.offending]
    assert any(abs(z - worst) < 1e-9 for z in named)
    assert all(o["block"].startswith("D_f L_ff") for o in c.offending)
    assert c.exact_ok is False
    failed = [s for s in c.exact["steps"] if not s["ok"]]
    assert failed and ("rounding" in failed[0]["why"] or "margin" in failed[0]["why"])
    assert "unstable: λ" in c.summary()


def test_recheck_from_json(six_cert):
    text = json.dumps(six_cert.to_dict())
    r = recheck(text)
    assert r.ok and not r.problems and len(r.proven) >= 6
    assert recheck(six_cert).ok and recheck(six_cert.exact).ok


@pytest.mark.parametrize(
    "path",
    [
        ("gains", 2, 0),
        ("weights", 0, 1),
        ("formation", 3, 0),
        ("P_formation", 1, 2, 0),
        ("P_velocity", 0, 0, 0),
        ("formation_bound",),
        ("H_ff", 0, 0),
    ],
)
def test_tampering_is_caught(six_cert, path):
    data = copy.deepcopy(six_cert.exact)
    target = data
    for key in path[:-1]:
        target = target[key]
    old = target[path[-1]]
    target[path[-1]] = "7/3" if old != "7/3" else "1"
    r = recheck(data)
    assert not r.ok
    assert any("digest mismatch" in p for p in r.problems)


def test_tampered_claims_fail_on_their_own(six_cert):
    """Even with a recomputed digest, a false claim does not survive the recheck."""
    from lapform.certify import _digest

    data = copy.deepcopy(six_cert.exact)
    data["formation_bound"] = "2"  # the margin is 1.057: Re λ > 2 is false
    data["digest"] = _digest(data)
    r = recheck(data)
    assert not r.ok and any("formation" in p for p in r.problems)


def test_bare_matrix_system_cannot_be_proven_exactly():
    s = lapform.load_scenario("paper-six")
    c = certify(FormationSystem(s.position_laplacian, s.gains, s.velocity_laplacian), exact=True)
    assert c.stable and c.exact_ok is False
    assert "without a shape" in c.exact["steps"][0]["why"]


@settings(max_examples=25)
@given(two_rooted_graphs(max_n=9), st.integers(0, 2**32 - 1), st.floats(0.5, 3.0))
def test_numeric_and_exact_verdicts_agree(case, seed, flip):
    n, edges, roots = case
    rng = np.random.default_rng(seed)
    shape = rng.integers(-5, 6, n) + 1j * rng.integers(-5, 6, n)
    try:
        lap = lapform.design_weights(edges, shape, leaders=roots)
    except (lapform.InvalidFormationError, lapform.DegenerateDesignError):
        return
    gains = lapform.design_gains(lap, method="ballantine", bound=2.0)
    d = gains.d.copy()
    if flip > 1.5:  # half of the cases: a random follower's gain turned around
        f = lap.followers[int(rng.integers(0, lap.followers.size))]
        d[f] = -d[f]
    sysm = FormationSystem(lap, d, edges)
    c = certify(sysm, exact=True)
    margin = sysm.formation_margin()
    if abs(margin) > 1e-5 and sysm.velocity_margin() > 1e-6:
        assert c.stable == (margin > 0)
        assert c.exact_ok == c.stable
        if c.exact_ok:
            assert recheck(c.exact).ok


def test_certificate_states_deployment_limits():
    cert = lapform.certify(lapform.design("paper-six"))
    # paper D2: the formation loop binds both (0.0115 s delay, 0.023 s Euler)
    assert cert.delay_margin == pytest.approx(0.0115, abs=5e-5)
    assert cert.max_sample_period == pytest.approx(0.0230, abs=5e-5)
    assert cert.limits["velocity"]["delay_margin"] > cert.delay_margin
    assert cert.to_dict()["max_sample_period"] == cert.max_sample_period


# ------------------------------------------------- deployment: sampled and delayed loop


def _rat(text: str) -> float:
    from fractions import Fraction

    return float(Fraction(text))


def _pairs_to_complex(rows) -> np.ndarray:
    return np.array([[_rat(a) + 1j * _rat(b) for a, b in row] for row in rows])


@pytest.fixture(scope="module")
def six_sampled():
    return certify(design("paper-six"), exact=True, sample_period=0.02)


def test_sampled_loop_proven_below_the_max_period(six_sampled):
    c = six_sampled
    assert c.max_sample_period == pytest.approx(0.02295, abs=5e-5)
    assert c.exact_ok and bool(c)
    sampled = c.exact["sampled"]
    assert sampled["period"] == "1/50"  # the shortest decimal of 0.02, exactly
    steps = [s for s in c.exact["steps"] if s["claim"].startswith("sampled ")]
    assert len(steps) == 2 and all(s["ok"] for s in steps)
    # the stored P is a discrete Lyapunov matrix of I − hM, checked here in floats
    b = design("paper-six").blocks()
    m = b["D_f"][:, None] * b["L_ff"]
    a = np.eye(m.shape[0]) - 0.02 * m
    p = _pairs_to_complex(sampled["P_formation"])
    np.testing.assert_allclose(p, p.conj().T, atol=0)
    assert np.linalg.eigvalsh(p)[0] > 0
    assert np.linalg.eigvalsh(p - a.conj().T @ p @ a)[0] > 0.5  # ≈ I by construction
    assert "sampled at h = 1/50 s proven stable" in c.summary()
    assert json.loads(json.dumps(c.to_dict()))["exact"]["sampled"]["period"] == "1/50"


def test_sampled_loop_fails_beyond_the_max_period_quoting_it():
    c = certify(design("paper-six"), exact=True, sample_period=0.03)
    assert c.stable and c.exact_ok is False and not bool(c)
    failed = [s for s in c.exact["steps"] if not s["ok"]]
    assert [s["claim"].split(" loop")[0] for s in failed] == ["sampled formation"]
    why = failed[0]["why"]
    assert f"{c.max_sample_period:.4g} s" in why and "0.02295" in why
    assert c.exact["sampled"]["P_formation"] is None
    velocity = [s for s in c.exact["steps"] if s["claim"].startswith("sampled velocity")]
    assert velocity[0]["ok"]  # H_ff allows 0.49 s
    r = recheck(c.exact)
    assert not r.ok and any("0.02295" in p for p in r.problems)
    assert "NOT proven" in c.summary()


def test_sampled_certificate_rechecks_and_catches_a_changed_period(six_sampled):
    from lapform.certify import _digest

    assert recheck(json.dumps(six_sampled.to_dict())).ok
    data = copy.deepcopy(six_sampled.exact)
    data["sampled"]["period"] = "3/100"
    r = recheck(data)
    assert not r.ok and any("digest mismatch" in p for p in r.problems)
    # with the digest recomputed, the P issued for h = 0.02 cannot prove h = 0.03
    data["digest"] = _digest(data)
    r = recheck(data)
    assert not r.ok and any(p.startswith("sampled formation loop at h = 3/100") for p in r.problems)


@pytest.mark.parametrize(
    ("path", "value", "culprit"),
    [
        (("sampled", "P_formation", 0, 0, 0), "-1", "sampled formation"),
        (("sampled", "P_velocity", 1, 1, 0), "-1", "sampled velocity"),
        (("delay", "formation_bound"), "1/50", "uniform delay τ < τ_lo = 1/50"),
        (("delay", "velocity_bound"), "1", "uniform delay τ < τ_lo = 1 s"),
        (("delay", "tau"), "3/250", "uniform delay τ < τ_lo = 23/2000"),
    ],
)
def test_false_deployment_claims_fail_on_their_own(six_sampled, path, value, culprit):
    from lapform.certify import _digest

    data = copy.deepcopy(six_sampled.exact)
    target = data
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    data["digest"] = _digest(data)
    r = recheck(data)
    assert not r.ok and any(p.startswith(culprit) for p in r.problems), r.problems


def test_delay_bound_is_a_tight_rigorous_lower_bound(six_cert):
    delay = six_cert.exact["delay"]
    tau_f, tau_v = _rat(delay["formation_bound"]), _rat(delay["velocity_bound"])
    lim = six_cert.limits
    assert 0.99 * lim["formation"]["delay_margin"] <= tau_f <= lim["formation"]["delay_margin"]
    assert 0.99 * lim["velocity"]["delay_margin"] <= tau_v <= lim["velocity"]["delay_margin"]
    tau_lo = min(tau_f, tau_v)
    assert 0.99 * six_cert.delay_margin <= tau_lo <= six_cert.delay_margin
    assert delay["formation_bound"] == "23/2000"  # paper D2: 0.0115 s
    claims = [s["claim"] for s in six_cert.exact["steps"] if s["claim"].startswith("uniform")]
    assert len(claims) == 2 and all("isolated (simple)" in c for c in claims)
    assert "uniform delay below 0.0115 s (formation)" in six_cert.summary()


@pytest.mark.parametrize(("tau", "ok"), [(0.011, True), (0.012, False)])
def test_given_delay_is_checked_against_the_bound(tau, ok):
    c = certify(design("paper-six"), exact=True, delay=tau)
    assert c.exact_ok is ok
    assert c.exact["delay"]["tau"] == ("11/1000" if ok else "3/250")
    failed = [s for s in c.exact["steps"] if not s["ok"]]
    if ok:
        assert not failed and recheck(c).ok
    else:
        assert len(failed) == 1 and "formation loop" in failed[0]["claim"]
        assert "τ_lo = 0.0115 s" in failed[0]["why"] and "0.012 s" in failed[0]["why"]


def test_delay_bound_with_multiple_eigenvalues():
    """Jordan blocks in both loops: the characteristic-polynomial route still bounds τ."""
    from lapform import _exact

    edges = [(0, 2), (1, 2), (0, 3), (2, 3)]
    lap = lapform.design_weights(edges, np.array([0, 1, 1 + 1j, 1j]), leaders=(0, 1))
    sysm = FormationSystem(lap, lapform.design_gains(lap, method="ballantine", bound=2.0).d, edges)
    c = certify(sysm, exact=True, sample_period=0.5, delay=0.78)
    assert c.exact_ok and recheck(c).ok
    steps = [s for s in c.exact["steps"] if s["claim"].startswith("uniform")]
    assert all("characteristic polynomial" in s["claim"] for s in steps)
    # H_ff = [[2, 0], [−1, 2]]: a 2×2 Jordan block at 2, τ* = (π/2)/2 exactly
    tau_v = _rat(c.exact["delay"]["velocity_bound"])
    assert 0.99 * np.pi / 4 <= tau_v <= np.pi / 4
    q = _exact.flint.fmpq
    jordan = [[(q(2), q(0)), (q(0), q(0))], [(q(-1), q(0)), (q(2), q(0))]]
    balls, isolated = _exact.eigen_enclosures(jordan, 128)
    assert not isolated and all(b.contains(2) for b in balls)
    distinct = [[(q(2), q(0)), (q(0), q(0))], [(q(-1), q(0)), (q(3), q(1))]]
    balls, isolated = _exact.eigen_enclosures(distinct, 128)
    assert isolated and len(balls) == 2 and balls[1].contains(_exact.flint.acb(3, 1))
    assert not certify(sysm, exact=True, delay=0.79).exact_ok  # π/4 = 0.7854 > 0.7853


@pytest.mark.parametrize("name", ["sample_period", "delay"])
@pytest.mark.parametrize("value", [0, -0.01, float("nan"), float("inf"), "0.02", True])
def test_bad_sample_period_or_delay_is_an_input_error(name, value):
    with pytest.raises(lapform.InputError, match=name) as err:
        certify(design("paper-six"), exact=True, **{name: value})
    assert isinstance(err.value, ValueError) and isinstance(err.value, lapform.LapformError)


@pytest.mark.parametrize("name", ["sample_period", "delay"])
def test_deployment_proof_needs_exact(name):
    with pytest.raises(lapform.InputError, match=f"{name}=0.01 .*pass exact=True"):
        certify(design("paper-six"), **{name: 0.01})


@settings(max_examples=20)
@given(two_rooted_graphs(max_n=9), st.integers(0, 2**32 - 1))
def test_deployment_proofs_on_random_teams(case, seed):
    n, edges, roots = case
    rng = np.random.default_rng(seed)
    shape = rng.integers(-5, 6, n) + 1j * rng.integers(-5, 6, n)
    try:
        lap = lapform.design_weights(edges, shape, leaders=roots)
    except (lapform.InvalidFormationError, lapform.DegenerateDesignError):
        return
    sysm = FormationSystem(lap, lapform.design_gains(lap, method="ballantine", bound=2.0).d, edges)
    if sysm.formation_margin() < 1e-5 or sysm.velocity_margin() < 1e-6:
        return
    num = certify(sysm)
    h = 0.9 * num.max_sample_period
    c = certify(sysm, exact=True, sample_period=h, delay=0.9 * num.delay_margin)
    assert c.exact_ok, [s for s in c.exact["steps"] if not s["ok"]]
    for loop in ("formation", "velocity"):
        tau = _rat(c.exact["delay"][f"{loop}_bound"])
        margin = c.limits[loop]["delay_margin"]
        # the float eigenvalues of a Jordan block are off by ~eps^(1/size): allow 1e-3
        assert 0.99 * margin <= tau <= margin * (1 + 1e-3)
    too_long = certify(sysm, exact=True, sample_period=1.01 * num.max_sample_period)
    assert too_long.exact_ok is False
