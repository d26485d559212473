"""Certificates: numeric python-control checks, exact proofs, recheck and tampering."""

from __future__ import annotations

import copy
import json
import random

import numpy as np
import pytest
import scipy.sparse as sp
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
    from lapform._certify import _digest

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


def _integer_shape_team(case, seed):
    """``(least-norm Laplacian, rng)`` of a random team with an integer shape, or ``None``."""
    n, edges, roots = case
    rng = np.random.default_rng(seed)
    shape = rng.integers(-5, 6, n) + 1j * rng.integers(-5, 6, n)
    try:
        return lapform.design_weights(edges, shape, leaders=roots), rng
    except (lapform.InvalidFormationError, lapform.DegenerateDesignError):
        return None


@settings(max_examples=25)
@given(two_rooted_graphs(max_n=9), st.integers(0, 2**32 - 1), st.floats(0.5, 3.0))
def test_numeric_and_exact_verdicts_agree(case, seed, flip):
    team = _integer_shape_team(case, seed)
    if team is None:
        return
    (lap, rng), edges = team, case[1]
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
    from lapform._certify import _digest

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
    from lapform._certify import _digest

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


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"gain_digits": -1}, "gain_digits must be >= 0, got -1"),
        ({"gain_digits": 2.5}, "gain_digits must be an integer, got 2.5"),
        ({"gain_digits": True}, "gain_digits must be an integer"),
        ({"gain_digits": 400}, "gain_digits must be <= 30, got 400"),
        ({"exact": "yes"}, "exact must be True or False"),
    ],
)
def test_bad_exact_options_are_input_errors(kwargs, match):
    # these reached python-flint as a TypeError / OverflowError, or were taken as true
    with pytest.raises(lapform.InputError, match=match):
        certify(design("paper-six"), **({"exact": True} | kwargs))


@pytest.mark.parametrize("name", ["sample_period", "delay"])
def test_deployment_proof_needs_exact(name):
    with pytest.raises(lapform.InputError, match=f"{name}=0.01 .*pass exact=True"):
        certify(design("paper-six"), **{name: 0.01})


@settings(max_examples=20)
@given(two_rooted_graphs(max_n=9), st.integers(0, 2**32 - 1))
def test_deployment_proofs_on_random_teams(case, seed):
    team = _integer_shape_team(case, seed)
    if team is None:
        return
    (lap, _), edges = team, case[1]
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


# ------------------------------------------- recheck hardening: untrusted certificates
#
# Contract: malformed or hostile input raises InputError naming the field, before any
# exact arithmetic; well-formed data with false claims gives ok=False with reasons.


@pytest.fixture(scope="module")
def six_full():
    """A paper-six certificate with every optional part (sampled and delayed loops)."""
    return certify(design("paper-six"), exact=True, sample_period=0.02, delay=0.01).exact


def _set(data: dict, path: tuple, value) -> dict:
    out = copy.deepcopy(data)
    target = out
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return out


#: The exact arithmetic a recheck runs after reading: a refusal must come before any.
_ELIMINATIONS = (
    "least_norm_weights",
    "row_residuals",
    "follower_block",
    "solve_shape",
    "embed",
    "positive_definite",
    "eigen_enclosures",
    "eigen_enclosures_counted",
    "delay_lower_bound",
)


def _refused(certificate, match: str) -> lapform.InputError:
    """recheck raises InputError matching ``match`` while reading, before any exact
    arithmetic (which would raise here): the caps bound the work, whatever the machine's
    speed."""
    from unittest import mock

    from lapform import _exact

    def ran(*args, **kwargs):
        raise AssertionError("the certificate was refused only after exact arithmetic ran")

    with mock.patch.multiple(_exact, **{name: ran for name in _ELIMINATIONS}):
        with pytest.raises(lapform.InputError, match=match) as err:
            recheck(certificate)
    assert str(err.value).startswith("certificate: ")
    assert isinstance(err.value, ValueError)
    return err.value


def _redigest(data: dict) -> dict:
    from lapform._certify import _digest

    data["digest"] = _digest(data)
    return data


def test_huge_exponent_is_refused_at_once(six_cert):
    data = _set(six_cert.exact, ("gains", 3, 0), "1e999999")
    _refused(data, r"^certificate: gains\[3\]\[0\]: '1e999999' is not a rational p/q")
    _refused(json.dumps(data), r"gains\[3\]\[0\]: '1e999999'")


@pytest.mark.parametrize(
    "text", ["1.5", "1e3", "1E3", " 3", "3 ", "3\n", "0x10", "1_000", "٣", "+-3", "3/-4", "", "/3"]
)
def test_only_the_strict_rational_grammar_is_read(six_cert, text):
    data = _set(six_cert.exact, ("weights", 1, 0), text)
    _refused(data, r"^certificate: weights\[1\]\[0\]: .* is not a rational p/q")


def test_zero_denominator_is_refused(six_cert):
    _refused(
        _set(six_cert.exact, ("formation_bound",), "1/0"), "formation_bound: .*zero denominator"
    )


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("9" * 501, "numerator of 501 digits: at most 500"),
        ("1/" + "7" * 501, "denominator of 501 digits: at most 500"),
        ("-" + "9" * 10**6, r"\(1000001 characters\) is too long"),
    ],
)
def test_too_many_digits_are_refused(six_cert, text, match):
    err = _refused(_set(six_cert.exact, ("P_formation", 1, 2, 1), text), match)
    assert str(err).startswith("certificate: P_formation[1][2][1]: ")
    assert len(str(err)) < 300  # the message quotes the number, not all of it


@pytest.mark.parametrize(
    "path", [("delay", "tau"), ("delay", "formation_bound"), ("formation", 2, 0)]
)
def test_digits_up_to_the_cap_are_read_and_judged(six_full, path):
    from lapform._exact import MAX_DIGITS

    r = recheck(_redigest(_set(six_full, path, "9" * MAX_DIGITS)))
    assert not r.ok and r.problems
    assert all(p.strip() and not p.endswith(": ") for p in r.problems)


@pytest.mark.parametrize(
    ("path", "text", "match"),
    [
        (("gains", 2, 0), "1/" + "3" * 101, r"^certificate: gains: its entries, scaled to"),
        (("P_formation", 1, 1, 0), "1/" + "3" * 101, r"P_formation: .* more than 100 digits"),
        (("sampled", "P_velocity", 0, 0, 0), "3" * 101, "sampled.P_velocity: .* than 100"),
        (("H_ff", 0, 1), "1/" + "3" * 101, r"H_ff: .* more than 100 digits \(at most 100 for the"),
        (("formation_bound",), "1/" + "3" * 101, "formation_bound: .* 101 digits: at most 100"),
        (("sampled", "period"), "3" * 101 + "/2", "sampled.period: .* 101 digits: at most 100"),
        (("weights", 0, 0), "9" * 500, r"weights: .* than 500 digits \(at most 500 for 4 "),
        (("formation", 0, 1), "1/" + "3" * 501, r"formation\[0\]\[1\]: .* 501 digits: at most 500"),
    ],
)
def test_numbers_the_eliminations_use_are_capped(six_full, path, text, match):
    """One long entry is enough: its denominator scales every entry of the matrix."""
    _refused(_set(six_full, path, text), match)


def test_the_team_cap_grows_with_the_team(six_cert):
    """ξ solved from the kernel grows with the team: its cap is 120 digits per follower."""
    from lapform._certify import MAX_DIGITS_PER_FOLLOWER, _read_body

    data = certify(_random_team("float", 12, 12), exact=True).exact
    cap = MAX_DIGITS_PER_FOLLOWER * (data["n"] - 2)
    long = "1/" + "7" * 600  # beyond 500, within 1200 for ten followers
    assert _read_body(_set(data, ("formation", 2, 0), long)).formation[2][0].q > 10**599
    _refused(_set(six_cert.exact, ("formation", 2, 0), long), "formation.* at most 500")
    _refused(_set(data, ("formation", 2, 0), "1/" + "7" * (cap + 1)), f"at most {cap}$")
    wide = _set(data, ("weights", 0, 0), "1/" + "7" * 450)
    assert _read_body(wide).n == 12
    wide["weights"][1][0] = "1/" + "3" * 449 + "1"
    wide["weights"][2][0] = "1/" + "1" * 449 + "3"  # three coprime 450-digit denominators
    _refused(wide, rf"^certificate: weights: .* more than {cap} digits \(at most {cap} for 10 ")


def test_max_length_digits_in_every_entry_are_refused_fast(six_full):
    """Every number 500 digits over its own denominator: the common-denominator cap bites."""
    from lapform._exact import MAX_DIGITS

    counter = iter(range(10**6))

    def swell(x):
        if isinstance(x, dict):
            return {
                k: x[k] if k in ("format", "digest", "steps") else swell(v) for k, v in x.items()
            }
        if isinstance(x, list):
            return [swell(v) for v in x]
        if isinstance(x, str) and x.lstrip("-").replace("/", "").isdigit():
            den = 10 ** (MAX_DIGITS - 1) + next(counter)
            return f"{'9' * MAX_DIGITS}/{den}"
        return x

    data = swell(six_full)
    _refused(data, r"^certificate: formation: its entries, scaled to integers by their least")
    _refused(json.dumps(data), "more than 500 digits")


def test_an_integer_beyond_pythons_digit_limit_is_refused(six_cert):
    text = json.dumps(six_cert.exact).replace('"n": 6', '"n": ' + "9" * 5000)
    _refused(text, "^certificate: not valid JSON: ")
    _refused(_set(six_cert.exact, ("n",), 10**5000), r"^certificate: n: an integer of \d+ bits")


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("{not json", r"^certificate: not valid JSON: line 1 col 2: Expecting property name"),
        ("", "^certificate: not valid JSON: line 1 col 1: Expecting value"),
        ("[" * 100_000, "^certificate: not valid JSON: "),
        ('{"format": "lapform-certificate/1", "n": NaN}', "NaN is not a number"),
        ('{"format": "lapform-certificate/1", "n": Infinity}', "Infinity is not a number"),
        ("[1, 2]", "expected a lapform-certificate/2 certificate .* got an array"),
        ("42", r"got 42 \(int\)"),
        ('{"format": "lapform-certificate/0"}', "format: 'lapform-certificate/0': not a"),
    ],
)
def test_non_json_text_is_an_input_error(text, match):
    _refused(text, match)


def test_truncated_json_is_an_input_error(six_full):
    text = json.dumps(six_full)
    for cut in (1, len(text) // 3, len(text) - 1):
        _refused(text[:cut], r"^certificate: not valid JSON: line 1 col \d+: ")
    _refused(text.encode()[: len(text) // 2], "not valid JSON")


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        (("gains", 0, 0), 1, r"gains\[0\]\[0\]: 1 \(int\) is not a rational p/q string"),
        (("weights", 2, 1), 0.5, r"weights\[2\]\[1\]: 0.5 \(float\) is not a rational"),
        (("formation_bound",), None, "formation_bound: null is not a rational"),
        (("n",), "6", r"^certificate: n: '6' is not an integer"),
        (("n",), 6.0, r"n: 6.0 \(float\) is not an integer"),
        (("n",), True, r"n: True \(bool\) is not an integer"),
        (("edges", 0, 1), "2", r"edges\[0\]\[1\]: '2' is not an integer"),
        (("delay", "precision"), "128", r"delay.precision: '128' is not an integer"),
        (("sampled", "max_period", "formation"), "0.02", "max_period.formation: '0.02' is not a"),
        (("sampled", "max_period", "velocity"), float("inf"), "inf .* is not a finite number"),
    ],
)
def test_wrong_types_name_the_field(six_full, path, value, match):
    _refused(_set(six_full, path, value), match)


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        (("sampled",), [], "sampled: expected an object, got an array"),
        (("delay",), "yes", "delay: expected an object, got 'yes'"),
        (("sampled", "max_period"), [0.1], "sampled.max_period: expected an object"),
        (("gains",), {}, "gains: expected an array, got an object"),
        (("P_formation", 0), {"0": 1}, r"P_formation\[0\]: expected an array, got an object"),
        (("edges",), "0,2", "edges: expected an array"),
    ],
)
def test_list_and_object_mixups_name_the_field(six_full, path, value, match):
    _refused(_set(six_full, path, value), match)


@pytest.mark.parametrize(
    "path",
    [
        ("n",),
        ("leaders",),
        ("formation",),
        ("edges",),
        ("weights",),
        ("gains",),
        ("formation_bound",),
        ("velocity_bound",),
        ("H_ff",),
        ("H_fl",),
        ("sampled", "period"),
        ("delay", "precision"),
    ],
)
def test_missing_keys_name_the_key(six_full, path):
    data = copy.deepcopy(six_full)
    target = data
    for key in path[:-1]:
        target = target[key]
    del target[path[-1]]
    _refused(data, f"^certificate: {'.'.join(path)}: missing$")


def test_missing_format_and_empty_certificates_are_refused(six_cert):
    data = copy.deepcopy(six_cert.exact)
    del data["format"]
    _refused(data, "format: null: not a lapform-certificate/2 certificate")
    _refused(lapform.certify(design("paper-six")), "no exact part: certify with exact=True")
    _refused({"exact": None, "stable": True}, "no exact part")


@pytest.mark.parametrize("n", [2001, 10**6, 2, -1])
def test_n_outside_the_cap_is_refused(six_cert, n):
    _refused(_set(six_cert.exact, ("n",), n), rf"^certificate: n: {n} \(int\) is outside 3\.\.2000")


def test_n_at_the_cap_with_wrong_shapes_is_refused_fast(six_full):
    from lapform._certify import MAX_AGENTS

    data = _set(six_full, ("n",), MAX_AGENTS)
    _refused(data, r"formation: has 6 entries, expected 2000 \(one point per agent\)")
    # shapes right up to P_formation: 2000 points, edges, weights and gains are read
    data["formation"] = [["0", "0"]] * MAX_AGENTS
    data["gains"] = data["numeric_gains"] = [["1", "0"]] * MAX_AGENTS
    _refused(data, r"P_formation: has 4 entries, expected 1998 \(a 1998×1998 matrix")


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        (("P_formation", 2), [["1", "0"]] * 3, r"P_formation\[2\]: has 3 entries, expected 4"),
        (("P_velocity",), [], r"P_velocity: has 0 entries, expected 4 \(a 4×4 matrix"),
        (("sampled", "P_formation", 0, 0), ["1"], r"P_formation\[0\]\[0\]: has 1 entries"),
        (("H_fl", 1), ["0", "0", "0"], r"H_fl\[1\]: has 3 entries, expected 2 \(a 4×2 matrix"),
        (("H_ff",), [["0"] * 4] * 5, "H_ff: has 5 entries, expected 4"),
        (("weights",), [["1", "0"]] * 3, r"weights: has 3 entries, expected \d+ \(one per edge\)"),
        (("gains", 4), ["1", "0", "0"], r"gains\[4\]: has 3 entries, expected 2"),
        (("edges", 1), [0, 1, 2], r"edges\[1\]: has 3 entries, expected 2"),
        (("edges",), [[0, 2]] * 31, "edges: has 31 entries, more than the 30 distinct edges"),
    ],
)
def test_shape_mismatches_name_the_field(six_full, path, value, match):
    _refused(_set(six_full, path, value), match)


@pytest.mark.parametrize(
    ("leaders", "match"),
    [
        ([0, 6], r"leaders\[1\]: 6 \(int\) is outside 0\.\.5"),
        ([-1, 1], r"leaders\[0\]: -1 \(int\) is outside 0\.\.5"),
        ([1, 1], "leaders: names agent 1 twice: the two leaders must differ"),
        ([0, 1, 2], r"leaders: has 3 entries, expected 2 \(the two leaders\)"),
        ([0], "leaders: has 1 entries, expected 2"),
    ],
)
def test_leaders_out_of_range_or_repeated(six_cert, leaders, match):
    _refused(_set(six_cert.exact, ("leaders",), leaders), match)


def test_bad_edges_are_refused(six_cert):
    edges = six_cert.exact["edges"]
    _refused(_set(six_cert.exact, ("edges", 0, 0), 6), r"edges\[0\]\[0\]: 6 \(int\) is outside")
    i = edges[2][1]
    _refused(
        _set(six_cert.exact, ("edges", 2), [i, i]), rf"edges\[2\]: \[{i}, {i}\] is a self-loop"
    )
    _refused(_set(six_cert.exact, ("edges", 3), edges[1]), r"edges\[3\]: .* repeats edges\[1\]")


def test_an_edge_into_a_leader_is_a_false_claim_not_malformed(six_cert):
    data = copy.deepcopy(six_cert.exact)
    data["edges"][0] = [data["edges"][0][1], data["leaders"][0]]
    r = recheck(_redigest(data))
    assert not r.ok and r.problems[0] == (
        f"leader rows of L are zero: edges[0] = {data['edges'][0]} points into leader "
        f"{data['leaders'][0]}: leaders hear nobody"
    )
    # the stored claims, issued for the true edges, are not the ones the data proves
    assert r.problems[1:] and all(p.startswith("steps") for p in r.problems[1:])


@pytest.mark.parametrize("bits", [52, 1025, 10**6])
def test_delay_precision_outside_its_range_is_refused(six_full, bits):
    """lapform issues 128 bits; 4096 would cost minutes of enclosures for a large team."""
    _refused(_set(six_full, ("delay", "precision"), bits), r"precision: .* outside 53\.\.1024")


@pytest.mark.parametrize(
    ("path", "value", "culprit", "reason"),
    [
        (("formation_bound",), "-1", "formation: Re λ(D_f L_ff) > -1", "γ = -1 must be positive"),
        (("formation_bound",), "0", "formation: Re λ(D_f L_ff) > 0", "γ = 0 must be positive"),
        (("velocity_bound",), "-1/2", "velocity: Re λ(H_ff) > -1/2", "γ = -1/2 must be positive"),
        (("delay", "formation_bound"), "-1/100", "uniform delay τ < τ_lo = -1/100", "must be"),
        (("delay", "velocity_bound"), "0", "uniform delay τ < τ_lo = 0 s", "τ_lo = 0 s must be"),
        (("delay", "tau"), "-1/100", "uniform delay", "the given delay τ = -1/100 s must be"),
        (("sampled", "period"), "-1/50", "sampled formation loop at h = -1/50", "h = -1/50 s must"),
        (("sampled", "period"), "0", "sampled velocity loop at h = 0", "h = 0 s must be positive"),
    ],
)
def test_a_bound_that_is_not_positive_fails_with_a_reason(six_full, path, value, culprit, reason):
    r = recheck(_redigest(_set(six_full, path, value)))
    assert not r.ok
    hits = [p for p in r.problems if p.startswith(culprit)]
    assert hits and all(reason in p for p in hits), r.problems


def _tampered(full: dict) -> list[dict]:
    """Well-formed certificates (digest recomputed) with false claims of every kind."""
    edits = [
        (("formation_bound",), "2"),
        (("formation_bound",), "-1"),
        (("velocity_bound",), "0"),
        (("velocity_bound",), "50"),
        (("gains", full["leaders"][0], 0), "2"),
        (("gains", 3, 0), "-1"),
        (("weights", 0, 0), "7/3"),
        (("formation", full["leaders"][1], 0), "0"),
        (("P_formation", 0, 0, 0), "-1"),
        (("P_formation", 0, 1, 1), "1/3"),  # not Hermitian
        (("P_velocity",), None),
        (("H_ff", 0, 0), "9"),
        (("H_fl", 0, 0), "1"),
        (("sampled", "period"), "1"),
        (("sampled", "period"), "-1"),
        (("sampled", "P_formation"), None),
        (("sampled", "P_velocity", 1, 1, 0), "-1"),
        (("sampled", "max_period"), {"formation": 0, "velocity": None}),
        (("delay", "formation_bound"), "1"),
        (("delay", "formation_bound"), None),
        (("delay", "velocity_bound"), "-1"),
        (("delay", "tau"), "1"),
        (("delay", "tau"), "0"),
        (("delay", "precision"), 53),
    ]
    return [_redigest(_set(full, path, value)) for path, value in edits]


def test_every_failing_step_has_a_reason(six_full):
    from lapform._certify import _check_claims

    failed = 0
    for data in _tampered(six_full):
        steps = _check_claims(data)["steps"]
        assert all(s["ok"] or s["why"].strip() for s in steps), steps
        failed += sum(not s["ok"] for s in steps)
        r = recheck(data)
        reasons = tuple(f"{s['claim']}: {s['why']}" for s in steps if not s["ok"])
        # the failed claims first, then the stored claims and numbers that differ
        assert r.problems[: len(reasons)] == reasons and len(r.problems) > len(reasons)
        assert all(p.strip() and not p.endswith(": ") for p in r.problems)
    assert failed >= 20


def test_unserialisable_extra_data_is_an_input_error(six_cert):
    data = copy.deepcopy(six_cert.exact)
    data["note"] = data
    _refused(data, "cannot be serialised as JSON")


def test_recheck_result_reads_and_serialises(six_cert):
    good = recheck(six_cert)
    assert good.summary().startswith("recheck: every claim PROVEN again")
    assert json.loads(json.dumps(good.to_dict())) == {
        "ok": True,
        "problems": [],
        "proven": list(good.proven),
        "format": "lapform-certificate/2",
        "notes": [],
        "agreed": list(good.agreed),
    }
    assert "steps (9 claims)" in good.agreed and "max_sample_period" in good.agreed
    bad = recheck(_set(six_cert.exact, ("digest",), "0"))
    assert not bad and "[FAILED] digest mismatch" in bad.summary()


def _number_sizes(exact: dict) -> dict:
    """What the caps bound, measured on a certificate, in digits.

    ``digits``: the longest numerator or denominator but ξ's; ``team``: ξ and the
    weights scaled to integers by the lcm of their denominators (they grow with the
    team: ξ solved from the kernel, the least-norm weights); ``matrix``: the same for
    the gains, H, the Lyapunov matrices, γ and h (shortest decimals, dyadic rounding);
    ``numeric``: the same for the designed gains (the shortest decimals of floats).
    """
    import math
    from fractions import Fraction

    fields: dict[str, list[Fraction]] = {}

    def walk(x, key):
        if isinstance(x, dict):
            for name, v in x.items():
                if name not in ("format", "digest", "steps", "model"):
                    walk(v, f"{key}.{name}".lstrip("."))
        elif isinstance(x, list):
            for v in x:
                walk(v, key)
        elif isinstance(x, str):
            fields.setdefault(key, []).append(Fraction(x))

    walk(exact, "")
    numeric = fields.pop("numeric_gains")  # the designed floats: their own cap

    def height(qs):
        lcm = math.lcm(*(q.denominator for q in qs))
        return max(len(str(lcm)), *(len(str(abs(q.numerator) * lcm // q.denominator)) for q in qs))

    team = ("formation", "weights")
    return {
        "numeric": height(numeric),
        "digits": max(
            max(len(str(abs(q.numerator))), len(str(q.denominator)))
            for key, qs in fields.items()
            if key != "formation"
            for q in qs
        ),
        "team": max(height(fields[key]) for key in team),
        "matrix": max(
            height(qs)
            for key, qs in fields.items()
            if key not in team and not key.startswith("delay.") and key != "gain_digits"
        ),
    }


def _random_team(kind: str, n: int, seed: int) -> FormationSystem:
    rng = np.random.default_rng(seed)
    edges = lapform.random_two_rooted(n, extra=n, seed=rng)
    if kind == "float":  # full-precision float coordinates: the longest weights
        shape = rng.uniform(-10, 10, n) + 1j * rng.uniform(-10, 10, n)
    elif kind == "kernel":  # a bare Laplacian of two-decimal shape: ξ solved exactly
        shape = np.round(rng.uniform(-10, 10, n), 2) + 1j * np.round(rng.uniform(-10, 10, n), 2)
    else:
        pts = rng.choice(441, n, replace=False)
        shape = (pts % 21 - 10) + 1j * (pts // 21 - 10)
    lap = lapform.design_weights(edges, shape, leaders=(0, 1))
    if kind == "kernel":
        lap = lapform.laplacian_from_matrix(lap.dense(), leaders=(0, 1))
    return FormationSystem(lap, lapform.design_gains(lap).d, edges)


@pytest.mark.parametrize(
    "which",
    [
        "paper-six",
        "paper-five",
        pytest.param(("float", 12, 12), id="float-12"),
        pytest.param(("int", 16, 17), id="int-16"),
        pytest.param(("kernel", 16, 16), id="kernel-16"),
        pytest.param(("float", 20, 20), id="float-20", marks=pytest.mark.slow),
    ],
)
def test_genuine_certificates_are_far_inside_the_caps(which):
    """The caps leave room over what lapform's own certificates need.

    Measured for the caps (sampled and delayed loops included; random teams up to
    n = 60 outside the suite): at most 40 digits a number (the weights of
    full-precision float shapes; the built-in scenarios 13), ξ and the weights scaled
    to integers at most 35 digits per follower (the same weights, or ξ solved from
    the kernel of a bare Laplacian), everything else at most 20.
    """
    from lapform._certify import MAX_DIGITS_PER_FOLLOWER, MAX_MATRIX_DIGITS
    from lapform._exact import MAX_DIGITS

    sysm = design(which) if isinstance(which, str) else _random_team(*which)
    num = certify(sysm)
    cert = certify(
        sysm, exact=True, sample_period=0.9 * num.max_sample_period, delay=0.9 * num.delay_margin
    )
    assert cert.exact_ok and recheck(cert).ok
    sizes = _number_sizes(cert.exact)
    k = cert.exact["n"] - 2
    assert 10 * sizes["digits"] <= MAX_DIGITS, sizes
    assert 3 * sizes["team"] <= max(MAX_DIGITS, MAX_DIGITS_PER_FOLLOWER * k), sizes
    assert 5 * sizes["matrix"] <= MAX_MATRIX_DIGITS, sizes
    assert 10 * sizes["numeric"] <= MAX_DIGITS, sizes


_JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**30), 10**30)
    | st.floats(allow_nan=False)
    | st.text(max_size=12)
    | st.from_regex(r"-?[0-9]{1,30}(/[0-9]{1,30})?", fullmatch=True)
    | st.sampled_from(["1e999999", "9" * 500, "9" * 501, "1/" + "7" * 500, "0", "1/0", "-1"]),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=8,
)


def _paths(x, prefix=()) -> list[tuple]:
    out = [prefix] if prefix else []
    if isinstance(x, dict):
        for k, v in x.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            out += _paths(v, (*prefix, i))
    return out


@st.composite
def _mutations(draw, base: dict):
    data = copy.deepcopy(base)
    # a seeded Random picks paths uniformly (sampled_from and st.randoms favour the first)
    rng = random.Random(draw(st.integers(0, 2**32 - 1)))
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(data)
        if not paths:
            break
        path = rng.choice(paths)
        parent = data
        for key in path[:-1]:
            parent = parent[key]
        key = path[-1]
        op = draw(st.sampled_from(["delete", "replace", "digits"]))
        if op == "delete":
            del parent[key]
        elif op == "digits" and isinstance(parent[key], str):
            at = draw(st.integers(0, len(parent[key])))
            ins = draw(st.from_regex(r"[0-9]{1,600}", fullmatch=True))
            parent[key] = parent[key][:at] + ins + parent[key][at:]
        else:
            parent[key] = draw(_JSON_VALUES)
    return data, draw(st.booleans())


def _body_text(data) -> str:
    return json.dumps({k: v for k, v in data.items() if k != "steps"}, sort_keys=True)


@pytest.fixture(scope="module")
def six_full_text(six_full):
    return _body_text(six_full)


@settings(max_examples=80, deadline=None)
@given(st.data())
def test_mutated_certificates_are_refused_or_rejected(six_full, six_full_text, data):
    mutated, as_text = data.draw(_mutations(six_full))
    try:
        r = recheck(json.dumps(mutated) if as_text else mutated)
    except lapform.InputError as err:
        assert str(err).startswith("certificate: ")
        return
    if _body_text(mutated) != six_full_text:
        assert not r.ok
    if not r.ok:
        assert r.problems and all(p.strip() and not p.endswith(": ") for p in r.problems)


def test_an_enclosure_endpoint_with_a_huge_exponent_is_refused():
    """to_fmpq would build 2**|exp| exactly: an exponent beyond ±2**20 bits is an error."""
    from lapform import _exact

    flint = _exact.flint
    assert _exact.to_fmpq(flint.arb(3) / 4) == flint.fmpq(3, 4)
    assert _exact.to_fmpq(flint.arb(2) ** 1000) == flint.fmpq(2**1000)
    with pytest.raises(ValueError, match="binary exponent"):
        _exact.to_fmpq(flint.arb(2) ** -(2**40))


def test_large_teams_are_certified_block_by_block(monkeypatch):
    """The per-block certificate agrees with the whole loop's, and its bound holds."""
    import scipy.linalg

    from lapform import _certify

    s = lapform.load_scenario("paper-six")
    system = design(s)
    whole = certify(system)
    monkeypatch.setattr(_certify, "WHOLE_LOOP_MAX", 0)
    blocks = certify(system)
    assert blocks.stable and whole.stable
    assert blocks.lyapunov["method"].startswith("per block")
    np.testing.assert_allclose(
        np.sort_complex(blocks.poles), np.sort_complex(whole.poles), atol=1e-9
    )
    assert blocks.decay_rate == pytest.approx(whole.decay_rate, rel=1e-9)
    assert blocks.dcgain_error < 1e-12 and blocks.lyapunov["residual"] < 1e-9
    assert blocks.lyapunov["max_eig_AtP_PA"] < 0 < blocks.lyapunov["min_eig_P"]
    # the composite bound ‖x(t)‖ <= K e^{−αt} ‖x(0)‖ holds on the follower loop
    k_bound, alpha = blocks.transient_bound
    a, _ = system.follower_matrices()
    rng = np.random.default_rng(0)
    x0 = rng.normal(size=(a.shape[0], 20)) + 1j * rng.normal(size=(a.shape[0], 20))
    for t in (0.1, 0.5, 1.0, 3.0, 10.0, 30.0):
        xt = scipy.linalg.expm(a * t) @ x0
        ratio = np.linalg.norm(xt, axis=0) / np.linalg.norm(x0, axis=0)
        assert np.all(ratio <= k_bound * np.exp(-alpha * t) * (1 + 1e-9))
    assert "per block" in blocks.summary()


def test_long_exact_proofs_are_announced_with_their_estimate(monkeypatch):
    from lapform import _certify

    assert _certify.exact_time_estimate(120) == pytest.approx(16 * _certify.EXACT_SECONDS_AT_60)
    monkeypatch.setattr(_certify, "EXACT_WARN_FOLLOWERS", 3)
    with pytest.warns(lapform.LapformWarning, match=r"exact proof of 4 followers is estimated"):
        cert = certify(design("paper-six"), exact=True)
    assert cert.exact_ok


def test_a_laplacian_without_gains_is_refused_with_the_way_to_certify_it():
    lap = lapform.build_system("paper-six").laplacian
    for value, shown in ((lap.dense(), "a 6 x 6 array of complex128"), (3, "got 3")):
        with pytest.raises(lapform.InputError) as err:
            lapform.certify(value)
        text = str(err.value)
        assert shown in text and "lapform.FormationSystem(L, gains, H)" in text
        assert "\n" not in text
    with pytest.raises(lapform.ScenarioError, match=r"got a 6 x 6 array of complex128$"):
        lapform.load_scenario(lap.dense())


class TestPlainArrays:
    def test_plain_arrays_certify_as_the_system_does(self):
        s = design("paper-six")
        ref = certify(s)
        for lap in (s.L, s.L.tolist(), sp.csr_array(s.L), s.laplacian):
            c = certify(lap, s.d, s.H)
            assert c.stable == ref.stable is True
            assert c.formation_margin == ref.formation_margin
            assert c.delay_margin == ref.delay_margin
            assert c.max_sample_period == ref.max_sample_period

    def test_a_complex_laplacian_with_arrays_is_proven_exactly(self):
        s = design("paper-six")
        c = certify(s.laplacian, s.d, s.H, exact=True)
        assert c.exact_ok is True and recheck(c.exact).ok
        bare = certify(s.L, s.d, s.H, exact=True)
        assert bare.stable and bare.exact_ok is False
        assert "without a shape" in bare.exact["steps"][0]["why"]

    def test_plain_leaders_are_used(self):
        # the paper's team with agents 0 and 5 swapped: its leaders are then (5, 1)
        s = design("paper-six")
        perm = np.array([5, 1, 2, 3, 4, 0])
        lap, d, h = s.L[np.ix_(perm, perm)], s.d[perm], s.H[np.ix_(perm, perm)]
        c = certify(lap, d, h, leaders=(5, 1))
        assert c.stable and c.formation_margin == pytest.approx(certify(s).formation_margin)
        with pytest.raises(lapform.InputError, match="row 0 of L is nonzero"):
            certify(lap, d, h)

    @pytest.mark.parametrize(
        ("args", "kwargs", "match"),
        [
            (("L",), {}, "no gains or velocity_laplacian"),
            (("L", "d"), {}, "but no velocity_laplacian:"),
            (("system", "d"), {}, "gains given with a system"),
            (("paper-six",), {"leaders": (0, 1)}, "leaders given with a scenario"),
            (("L", "d[:3]", "H"), {}, "gains"),
        ],
    )
    def test_incomplete_or_doubled_arguments_are_named(self, args, kwargs, match):
        s = design("paper-six")
        values = {"L": s.L, "d": s.d, "H": s.H, "system": s, "d[:3]": s.d[:3]}
        with pytest.raises(lapform.InputError, match=match):
            certify(*(values.get(a, a) for a in args), **kwargs)


# ------------------------------------ a certificate covers every claim and number it states


def _redigest_whole(whole: dict) -> dict:
    from lapform._certify import _whole_digest

    whole["digest"] = _whole_digest(whole)
    return whole


@pytest.mark.parametrize("redigest", [False, True])
def test_an_edited_claim_text_fails_the_recheck(six_sampled, redigest):
    """The digest covers the claims, and recheck compares each with the one it proves."""
    data = copy.deepcopy(six_sampled.exact)
    i = next(i for i, s in enumerate(data["steps"]) if s["claim"].startswith("sampled formation"))
    proven = data["steps"][i]["claim"]
    data["steps"][i]["claim"] = proven.replace("h = 1/50 s", "h = 1/10 s")
    if redigest:
        _redigest(data)
    r = recheck(data)
    assert not r.ok
    assert any(p.startswith("digest mismatch") for p in r.problems) is not redigest
    (named,) = [p for p in r.problems if p.startswith(f"steps[{i}].claim: ")]
    assert "stored 'sampled formation loop at h = 1/10 s" in named
    assert "recheck proves 'sampled formation loop at h = 1/50 s" in named
    # a stored verdict turned around is caught the same way
    flipped = _set(six_sampled.exact, ("steps", 0, "ok"), False)
    assert any(
        p.startswith("steps[0].ok: stored false, recheck proves true")
        for p in recheck(_redigest(flipped)).problems
    )


def test_a_forged_max_sample_period_with_a_recomputed_digest_fails(six_sampled):
    good = six_sampled.to_dict()
    assert recheck(json.dumps(good)).ok  # the whole certificate, as certify -o writes it
    # the top-level figure a reader deploys by, with the whole certificate's digest redone
    forged = _redigest_whole(_set(good, ("max_sample_period",), 0.03))
    r = recheck(json.dumps(forged))
    assert not r.ok and not any(p.startswith("digest") for p in r.problems)
    (named,) = [p for p in r.problems if p.startswith("max_sample_period: ")]
    assert "stored 0.03, recheck proves 0.02295425" in named
    # the same number inside the exact part, with the exact part's digest redone
    exact = _redigest(_set(six_sampled.exact, ("sampled", "max_period", "formation"), 0.03))
    r = recheck(exact)
    assert not r.ok and not any(p.startswith("digest") for p in r.problems)
    (named,) = [p for p in r.problems if p.startswith("sampled.max_period.formation: ")]
    assert "stored 0.03 s, recheck proves 0.02295425" in named
    # within the documented rounding (1e-9 for the exact part) a stored number agrees
    mp = six_sampled.exact["sampled"]["max_period"]["formation"]
    near = _set(six_sampled.exact, ("sampled", "max_period", "formation"), mp * (1 + 1e-12))
    assert recheck(_redigest(near)).ok


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        (("limits", "velocity", "max_sample_period"), 1.0, "limits.velocity.max_sample_period"),
        (("delay_margin",), 0.02, "delay_margin"),
        (("formation_margin",), 2.0, "formation_margin"),
        (("stable",), False, "stable"),
        (("exact_ok",), False, "exact_ok"),
        (("transient_bound",), [1.0, 5.0], "transient_bound"),
        (("poles", 0), [-50.0, 0.0], "poles[0]"),
        (("exact", "delay", "formation_bound"), "1/100", "delay.formation_bound"),
        (("exact", "numeric_gains", 2, 0), "3", "numeric_gains[2]"),
        (("exact", "delay", "model"), "no delay", "delay.model"),
        (("exact", "max_sample_period"), "1", "max_sample_period: not a field"),
    ],
)
def test_every_stored_figure_is_compared(six_sampled, path, value, field):
    whole = _set(six_sampled.to_dict(), path, value)
    _redigest(whole["exact"])
    r = recheck(_redigest_whole(whole))
    assert not r.ok and any(p.startswith(field) for p in r.problems), r.problems


def _old_format(cert) -> dict:
    """The whole certificate as lapform-certificate/1 wrote it: no numeric_gains, no digest
    of the whole, and the exact digest over every field but ``digest`` and ``steps``."""
    import hashlib

    whole = cert.to_dict()
    del whole["digest"]
    exact = whole["exact"]
    exact["format"] = "lapform-certificate/1"
    del exact["numeric_gains"]
    body = {k: v for k, v in exact.items() if k not in ("digest", "steps")}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"))
    exact["digest"] = hashlib.sha256(text.encode()).hexdigest()
    return whole


def test_an_old_format_certificate_still_rechecks_and_says_so(six_sampled):
    old = _old_format(six_sampled)
    for form in (old, old["exact"], json.dumps(old)):
        r = recheck(form)
        assert r.ok, r.problems
        assert r.format == "lapform-certificate/1" and r.old_format
        assert r.notes and r.notes[0].startswith("old format lapform-certificate/1: its digest")
        assert "(old format lapform-certificate/1)" in r.summary().splitlines()[0]
        assert r.proven == recheck(six_sampled).proven
    assert not recheck(six_sampled).old_format and not recheck(six_sampled).notes
    # its stored claims and numbers are compared too, though its digest leaves out steps
    edited = _set(old, ("exact", "steps", 0, "claim"), "L·1 = 0 and every claim holds")
    r = recheck(edited)
    assert not r.ok and any(p.startswith("steps[0].claim: stored") for p in r.problems)
    r = recheck(_set(old, ("max_sample_period",), 0.03))
    assert not r.ok and any(p.startswith("max_sample_period: stored 0.03") for p in r.problems)
    r = recheck(_set(old, ("exact", "gains", 3, 0), "-3"))
    assert not r.ok and "digest mismatch: the certificate was altered" in r.problems[0]


@pytest.fixture(scope="module")
def paper_six_system():
    return design("paper-six")


def test_certify_takes_the_period_and_delay_from_the_robot(paper_six_system):
    robot = lapform.Robot(sample_period=0.02, max_speed=1.0, delay=0.01)
    by_robot = certify(paper_six_system, exact=True, robot=robot)
    by_hand = certify(paper_six_system, exact=True, sample_period=0.02, delay=0.01)
    assert by_robot.exact == by_hand.exact and by_robot.exact_ok
    assert (
        by_robot.exact["sampled"]["period"] == "1/50" and by_robot.exact["delay"]["tau"] == "1/100"
    )
    assert by_robot.max_sample_period == by_hand.max_sample_period
    as_table = certify(paper_six_system, exact=True, robot=robot.to_dict(), sample_period=0.02)
    assert as_table.exact == by_hand.exact  # a given value equal to the robot's is kept
    # delay defaults to one period; a delay of 0 asks for no delay claim
    at_once = certify(paper_six_system, exact=True, robot=lapform.Robot(0.02, 1.0, delay=0))
    assert at_once.exact["delay"]["tau"] is None and at_once.exact_ok


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"sample_period": 0.01},
            r"sample_period=0.01 contradicts the robot's sample_period = 0.02 s",
        ),
        ({"delay": 0.005}, r"delay=0.005 contradicts the robot's delay = 0.01 s"),
    ],
)
def test_a_period_or_delay_contradicting_the_robot_is_an_input_error(
    paper_six_system, kwargs, match
):
    robot = lapform.Robot(sample_period=0.02, max_speed=1.0, delay=0.01)
    with pytest.raises(lapform.InputError, match=match):
        certify(paper_six_system, exact=True, robot=robot, **kwargs)
    with pytest.raises(lapform.InputError, match=r"from robot.sample_period\) .*pass exact=True"):
        certify(paper_six_system, robot=robot)
    with pytest.raises(lapform.InputError, match=r"robot must be a lapform\.Robot"):
        certify(paper_six_system, exact=True, robot=0.02)
