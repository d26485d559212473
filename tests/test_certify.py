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
