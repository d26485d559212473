"""Stability certificates: python-control numerics and exact rational proofs.

:func:`certify` checks a :class:`~lapform.system.FormationSystem` numerically (poles,
Lyapunov matrix, DC gain, decay rate) and, with ``exact=True``, proves in rational
arithmetic that

1. L·1 = 0, L·ξ = 0 and rank L = n − 2 for the exact Laplacian (so ker L = S_ξ);
2. the deployed (rounded) gains give Re λ(D_f L_ff) > γ_f: a rational Hermitian P ≻ 0
   with (M − γ_f I)ᴴP + P(M − γ_f I) ≻ 0, M = D_f L_ff;
3. Re λ(H_ff) > γ_v likewise for the velocity consensus;

with both definiteness claims shown by exact symmetric elimination (Sylvester's
criterion). The exact certificate is plain JSON that :func:`recheck` verifies from
scratch, with a digest that exposes any edit.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import scipy.linalg

from .exceptions import InputError

__all__ = ["Certificate", "RecheckResult", "certify", "recheck"]

CERTIFICATE_FORMAT = "lapform-certificate/1"


@dataclass(frozen=True, eq=False)
class Certificate:
    """What :func:`certify` established about a formation system.

    Attributes
    ----------
    stable : bool
        All follower poles in the open left half-plane (numerically).
    formation_margin, velocity_margin : float
        min Re λ(D_f L_ff) and min Re λ(H_ff).
    poles : ndarray of complex
        Poles of the follower state space (python-control).
    offending : tuple of dict
        For an unstable design: each eigenvalue with Re λ <= 0, with which block it
        belongs to.
    lyapunov : dict
        ``min_eig_P``, ``max_eig_AtP_PA`` (must be < 0), ``residual`` of
        AᵀP + PA + I = 0, or ``None`` entries when unstable.
    dcgain_error : float or None
        max |dcgain − realify(−L_ff⁻¹L_fl)| over the position inputs.
    decay_rate : float
        Spectral abscissa bound: every mode decays at least like exp(−decay_rate·t).
    transient_bound : tuple of float or None
        ``(K, α)`` with ‖x(t)‖ <= K·exp(−α t)·‖x(0)‖ from the Lyapunov matrix.
    exact : dict or None
        The exact certificate (see :func:`recheck`), when asked for.
    exact_ok : bool or None
        Whether every exact claim was proven.
    seconds : dict
        Time of the numeric and exact parts.
    delay_margin : float
        The largest uniform feedback delay (s) both loops tolerate,
        min over λ of (π/2 − |arg λ|)/|λ| (0 when unstable).
    max_sample_period : float
        The largest forward-Euler / zero-order-hold period (s) for both loops,
        min over λ of 2 Re λ/|λ|² (0 when unstable).
    limits : dict
        ``{"formation": {...}, "velocity": {...}}``: delay margin, max sample period,
        damping and max modulus of each loop (see :func:`~lapform.deployment_limits`).
    """

    stable: bool
    formation_margin: float
    velocity_margin: float
    poles: np.ndarray = field(repr=False)
    offending: tuple = field(default=(), repr=False)
    lyapunov: dict = field(default_factory=dict, repr=False)
    dcgain_error: float | None = None
    decay_rate: float = 0.0
    transient_bound: tuple | None = None
    exact: dict | None = field(default=None, repr=False)
    exact_ok: bool | None = None
    seconds: dict = field(default_factory=dict, repr=False)
    delay_margin: float = 0.0
    max_sample_period: float = 0.0
    limits: dict = field(default_factory=dict, repr=False)

    def __bool__(self) -> bool:
        return self.stable and self.exact_ok is not False

    def summary(self) -> str:
        """What was shown, numerically and exactly."""
        verdict = "STABLE" if self.stable else "NOT STABLE"
        lines = [
            f"certificate: {verdict} (numeric: {len(self.poles)} follower poles, python-control)",
            f"  formation margin min Re λ(D_f L_ff) = {self.formation_margin:.6g}",
            f"  velocity margin  min Re λ(H_ff)     = {self.velocity_margin:.6g}",
        ]
        if self.stable:
            lines.append(
                f"  deployment: delay margin {self.delay_margin:.4g} s, max sample period "
                f"{self.max_sample_period:.4g} s (both loops; formation "
                f"{self.limits['formation']['delay_margin']:.4g} s / "
                f"{self.limits['formation']['max_sample_period']:.4g} s, velocity "
                f"{self.limits['velocity']['delay_margin']:.4g} s / "
                f"{self.limits['velocity']['max_sample_period']:.4g} s)"
            )
        for o in self.offending:
            lam = complex(*o["eigenvalue"])
            lines.append(f"  unstable: λ = {lam:.4g} of {o['block']}")
        if self.lyapunov.get("min_eig_P") is not None:
            ly = self.lyapunov
            lines.append(
                f"  Lyapunov (control.lyap): P ≻ 0 (min eig {ly['min_eig_P']:.3g}), "
                f"AᵀP + PA ≺ 0 (max eig {ly['max_eig_AtP_PA']:.3g}), residual {ly['residual']:.1e}"
            )
        if self.dcgain_error is not None:
            lines.append(
                f"  DC gain equals −L_ff⁻¹L_fl to {self.dcgain_error:.1e}: followers settle on "
                f"the similar formation the leaders define"
            )
        if self.transient_bound is not None:
            k, a = self.transient_bound
            lines.append(
                f"  decay: every mode like exp(−{self.decay_rate:.4g} t); "
                f"‖x(t)‖ <= {k:.3g}·exp(−{a:.3g} t)·‖x(0)‖"
            )
        if self.exact is not None:
            head = "PROVEN EXACTLY" if self.exact_ok else "exact proof INCOMPLETE"
            lines.append(f"  {head} (rational arithmetic, python-flint):")
            for step in self.exact["steps"]:
                mark = "proven" if step["ok"] else "FAILED"
                lines.append(f"    [{mark}] {step['claim']}")
                if not step["ok"] and step.get("why"):
                    lines.append(f"             {step['why']}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """JSON-safe form (the exact certificate included as is)."""
        return {
            "stable": self.stable,
            "formation_margin": self.formation_margin,
            "velocity_margin": self.velocity_margin,
            "poles": [[float(z.real), float(z.imag)] for z in self.poles],
            "offending": list(self.offending),
            "lyapunov": self.lyapunov,
            "dcgain_error": self.dcgain_error,
            "delay_margin": self.delay_margin,
            "max_sample_period": self.max_sample_period,
            "limits": self.limits,
            "decay_rate": self.decay_rate,
            "transient_bound": None if self.transient_bound is None else list(self.transient_bound),
            "exact": self.exact,
            "exact_ok": self.exact_ok,
            "seconds": self.seconds,
        }


def _numeric(system) -> dict:
    import control

    b = system.blocks()
    m = b["D_f"][:, None] * b["L_ff"]
    lam_f = np.linalg.eigvals(m)
    lam_v = np.linalg.eigvals(b["H_ff"])
    sys_ss = system.to_statespace()
    poles = np.asarray(control.poles(sys_ss))
    stable = bool(np.all(poles.real < 0) and lam_f.real.min() > 0 and lam_v.real.min() > 0)
    offending = [
        {"eigenvalue": [float(z.real), float(z.imag)], "block": "D_f L_ff (formation)"}
        for z in lam_f[lam_f.real <= 0]
    ] + [
        {"eigenvalue": [float(z.real), float(z.imag)], "block": "H_ff (velocity consensus)"}
        for z in lam_v[lam_v.real <= 0]
    ]
    out = {
        "stable": stable,
        "formation_margin": float(lam_f.real.min()),
        "velocity_margin": float(lam_v.real.min()),
        "poles": poles,
        "offending": tuple(offending),
        "decay_rate": float(-poles.real.max()),
        "lyapunov": {"min_eig_P": None, "max_eig_AtP_PA": None, "residual": None},
        "dcgain_error": None,
        "transient_bound": None,
    }
    from .gains._region import spectrum_limits

    lim_f, lim_v = spectrum_limits(lam_f), spectrum_limits(lam_v)
    out["limits"] = {"formation": lim_f, "velocity": lim_v}
    out["delay_margin"] = min(lim_f["delay_margin"], lim_v["delay_margin"])
    out["max_sample_period"] = min(lim_f["max_sample_period"], lim_v["max_sample_period"])
    if not stable:
        return out
    a = np.asarray(sys_ss.A)
    p = control.lyap(a.T, np.eye(a.shape[0]))
    p = (p + p.T) / 2
    q = a.T @ p + p @ a
    eig_p = np.linalg.eigvalsh(p)
    out["lyapunov"] = {
        "min_eig_P": float(eig_p[0]),
        "max_eig_AtP_PA": float(np.linalg.eigvalsh((q + q.T) / 2)[-1]),
        "residual": float(np.abs(q + np.eye(a.shape[0])).max()),
    }
    # AᵀP + PA = −I  ⇒  d/dt xᵀPx = −|x|² <= −xᵀPx / λmax(P)
    alpha = 1.0 / (2.0 * eig_p[-1])
    out["transient_bound"] = (float(np.sqrt(eig_p[-1] / eig_p[0])), float(alpha))
    k = system.followers.size
    gain = np.asarray(control.dcgain(sys_ss))
    ssm = system.steady_state_map()
    target = np.block([[ssm.real, -ssm.imag], [ssm.imag, ssm.real]])
    pos_cols = [0, 1, 4, 5]  # Re p_l, Im p_l among [Re p, Re v, Im p, Im v]
    out["dcgain_error"] = float(np.abs(gain[:, pos_cols] - target).max()) if k else 0.0
    return out


def certify(system, *, exact: bool = False, gain_digits: int = 6) -> Certificate:
    """Certify a formation system's stability, numerically and (optionally) exactly.

    Parameters
    ----------
    system : FormationSystem or Scenario or str
        The closed loop (a scenario or built-in name is designed first).
    exact : bool
        Also prove the claims in exact rational arithmetic (see the module notes).
    gain_digits : int
        Decimal places the deployed gains are rounded to before the exact proof.

    Returns
    -------
    Certificate
        ``stable=False`` with the offending eigenvalues for an unstable design; an
        exact proof that cannot be completed says which step failed.

    Examples
    --------
    >>> import lapform
    >>> cert = lapform.certify(lapform.design("paper-six"), exact=True)
    >>> cert.stable, cert.exact_ok
    (True, True)
    """
    from .system import FormationSystem, design

    if not isinstance(system, FormationSystem):
        system = design(system)
    t0 = time.perf_counter()
    num = _numeric(system)
    t1 = time.perf_counter()
    exact_cert = None
    exact_ok = None
    if exact:
        exact_cert = _exact_certificate(system, num, gain_digits)
        exact_ok = all(step["ok"] for step in exact_cert["steps"])
    t2 = time.perf_counter()
    return Certificate(
        stable=num["stable"],
        formation_margin=num["formation_margin"],
        velocity_margin=num["velocity_margin"],
        poles=num["poles"],
        offending=num["offending"],
        lyapunov=num["lyapunov"],
        dcgain_error=num["dcgain_error"],
        decay_rate=num["decay_rate"],
        transient_bound=num["transient_bound"],
        exact=exact_cert,
        exact_ok=exact_ok,
        seconds={"numeric": t1 - t0, "exact": t2 - t1 if exact else 0.0},
        delay_margin=num["delay_margin"],
        max_sample_period=num["max_sample_period"],
        limits=num["limits"],
    )


# --------------------------------------------------------------------------- exact


def _pair(q) -> list[str]:
    return [str(q[0]), str(q[1])]


def _rational_bound(margin: float) -> str:
    """A short rational just below ``0.9·margin`` (the claimed margin lower bound)."""
    if margin <= 0:
        return "0"
    target = 0.9 * margin
    exp = int(np.floor(np.log10(target)))
    step = 10.0 ** (exp - 2)
    return str(Fraction(int(np.floor(target / step)), 1) * Fraction(10) ** (exp - 2))


def _lyapunov_rational(m: np.ndarray, gamma: float) -> list:
    """A Hermitian P on a dyadic grid with (M − γ)ᴴP + P(M − γ) ≈ I.

    Entries are rounded to multiples of 2⁻ᵉ with 2⁻ᵉ ≈ 1e-12·max|P|: small exact
    rationals, far below what could spoil the definiteness of the (near-identity) Q.
    """
    from . import _exact

    k = m.shape[0]
    shifted = m - gamma * np.eye(k)
    p = scipy.linalg.solve_continuous_lyapunov(shifted.conj().T, np.eye(k))
    p = (p + p.conj().T) / 2
    exponent = int(np.ceil(np.log2(1e12 / max(float(np.abs(p).max()), 1e-300))))
    rows = []
    for r in range(k):
        row = []
        for c in range(k):
            z = p[r, c] if c >= r else np.conj(p[c, r])
            im = _exact.dyadic(z.imag, exponent) if r != c else _exact.ZERO
            row.append((_exact.dyadic(z.real, exponent), im))
        rows.append(row)
    return rows


def _exact_certificate(system, num: dict, gain_digits: int) -> dict:
    from . import _exact
    from .weights import exact_data

    steps: list[dict] = []

    def step(claim: str, ok: bool, why: str = ""):
        steps.append({"claim": claim, "ok": bool(ok), "why": "" if ok else why})
        return ok

    lap = system.laplacian
    n = system.n
    f = system.followers
    lead = system.leaders
    data: dict = {"format": CERTIFICATE_FORMAT, "n": n, "leaders": list(lead), "steps": steps}
    if lap is None or lap.formation is None:
        step(
            "exact Laplacian",
            False,
            "the system was built from a bare matrix without a shape; build it from a "
            "ComplexLaplacian (laplacian_from_matrix) so ξ is known",
        )
        return data
    w, xi, _ = exact_data(lap)
    if xi is None:
        step("L_ff nonsingular", False, "L_ff is exactly singular: rank L < n − 2")
        return data
    g = lap.edge_list
    data["formation"] = [_pair(q) for q in xi]
    data["edges"] = [[int(j), int(i)] for j, i in zip(g.sources, g.targets, strict=True)]
    data["weights"] = [_pair(q) for q in w]

    scale = 10**gain_digits
    gains = []
    for z in system.d:
        re = _exact.flint.fmpq(round(z.real * scale), scale)
        im = _exact.flint.fmpq(round(z.imag * scale), scale)
        gains.append((re, im))
    for r in lead:
        gains[r] = (_exact.flint.fmpq(1), _exact.ZERO)
    data["gains"] = [_pair(q) for q in gains]
    data["gain_digits"] = gain_digits

    rounded = np.array([_exact.to_complex(q) for q in gains])
    b = system.blocks()
    m_num = rounded[f][:, None] * b["L_ff"]
    margin_rounded = float(np.linalg.eigvals(m_num).real.min())
    data["formation_bound"] = _rational_bound(margin_rounded)
    data["velocity_bound"] = _rational_bound(num["velocity_margin"])
    if margin_rounded <= 0:
        step(
            f"gains rounded to {gain_digits} decimals keep the loop stable",
            False,
            f"rounding breaks stability: margin of the rounded gains is {margin_rounded:.3g}",
        )
        return data
    gf = float(Fraction(data["formation_bound"]))
    data["P_formation"] = [[_pair(q) for q in row] for row in _lyapunov_rational(m_num, gf)]
    hff = b["H_ff"]
    if num["velocity_margin"] > 0:
        gv = float(Fraction(data["velocity_bound"]))
        data["P_velocity"] = [
            [_pair(q) for q in row] for row in _lyapunov_rational(hff.astype(complex), gv)
        ]
    # H is rebuilt from the decimals it prints as
    data["H_ff"] = [[str(_exact.rational(float(v))) for v in row] for row in hff]
    data["H_fl"] = [[str(_exact.rational(float(v))) for v in row] for row in b["H_fl"]]
    checked = _check_claims(data)
    steps.extend(checked["steps"])
    data["digest"] = _digest(data)
    return data


def _digest(data: dict) -> str:
    body = {k: v for k, v in data.items() if k not in ("digest", "steps")}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _check_claims(data: dict) -> dict:
    """Verify every exact claim of a certificate body from its own data."""
    from . import _exact

    steps: list[dict] = []

    def step(claim, ok, why=""):
        steps.append({"claim": claim, "ok": bool(ok), "why": "" if ok else why})
        return ok

    def gq(pair):
        return (_exact.parse(pair[0]), _exact.parse(pair[1]))

    n = int(data["n"])
    lead = tuple(int(v) for v in data["leaders"])
    f = [v for v in range(n) if v not in lead]
    xi = [gq(p) for p in data["formation"]]
    edges = np.array(data["edges"], dtype=np.int64).reshape(-1, 2)
    src, dst = edges[:, 0], edges[:, 1]
    w = [gq(p) for p in data["weights"]]
    if np.any(np.isin(dst, lead)):
        step("leader rows of L are zero", False, "an edge points into a leader")
        return {"steps": steps}
    ones = [(_exact.flint.fmpq(1), _exact.ZERO)] * n
    r1 = _exact.row_residuals(n, src, dst, w, ones)
    step(
        "L·1 = 0 (every follower's diagonal is the exact sum of its weights)",
        all(a == 0 and b == 0 for a, b in r1),
        "row sums are not zero",
    )
    rx = _exact.row_residuals(n, src, dst, w, xi)
    bad = [i for i, (a, b) in enumerate(rx) if a != 0 or b != 0]
    step("L·ξ = 0 exactly", not bad, f"(L·ξ)_{bad[0]} ≠ 0" if bad else "")
    distinct = xi[lead[0]] != xi[lead[1]]
    block = _exact.follower_block(n, f, src, dst, w)
    det = block.det()
    step(
        "rank L = n − 2 (det of L_ff's real embedding ≠ 0, ξ_r1 ≠ ξ_r2)",
        det != 0 and distinct,
        "L_ff is singular" if det == 0 else "the leaders share a shape point",
    )

    d = [gq(p) for p in data["gains"]]
    step(
        "leaders' gains are 1",
        all(d[r] == (_exact.flint.fmpq(1), _exact.ZERO) for r in lead),
        "a leader's gain is not 1",
    )
    # M = D_f L_ff in the real embedding: scale row r of L_ff by d_r
    k = len(f)
    lff = _exact.unembed(block)
    m = [[_mul(d[f[r]], lff[r][c]) for c in range(k)] for r in range(k)]
    _definite_claim(
        step,
        m,
        data.get("P_formation"),
        data["formation_bound"],
        "formation: Re λ(D_f L_ff) > {γ}: P ≻ 0 and (M − γI)ᴴP + P(M − γI) ≻ 0, M = D_f L_ff",
    )
    if "H_ff" in data:
        hff = [[(_exact.parse(v), _exact.ZERO) for v in row] for row in data["H_ff"]]
        hfl = [[_exact.parse(v) for v in row] for row in data["H_fl"]]
        sums_ok = all(
            sum((hff[r][c][0] for c in range(k)), _exact.ZERO) + sum(hfl[r], _exact.ZERO) == 0
            for r in range(k)
        )
        step("H·1 = 0 on the follower rows", sums_ok, "a row of H does not sum to zero")
        _definite_claim(
            step,
            hff,
            data.get("P_velocity"),
            data["velocity_bound"],
            "velocity: Re λ(H_ff) > {γ}: P ≻ 0 and (H_ff − γI)ᵀP + P(H_ff − γI) ≻ 0",
        )
    return {"steps": steps}


def _mul(a, b):
    return (a[0] * b[0] - a[1] * b[1], a[0] * b[1] + a[1] * b[0])


def _definite_claim(step, m, p_data, bound: str, template: str):
    from . import _exact

    claim = template.format(γ=bound)
    if p_data is None:
        step(claim, False, "no Lyapunov matrix: the numeric margin is not positive")
        return
    gamma = _exact.parse(bound)
    k = len(m)
    shifted = [
        [(m[r][c][0] - (gamma if r == c else 0), m[r][c][1]) for c in range(k)] for r in range(k)
    ]
    p = [[(_exact.parse(a), _exact.parse(b)) for a, b in row] for row in p_data]
    emb_m = _exact.embed(shifted)
    emb_p = _exact.embed(p)
    q = emb_m.transpose() * emb_p + emb_p * emb_m
    ok_p, idx_p = _exact.positive_definite(emb_p)
    if not ok_p:
        step(claim, False, f"P is not positive definite (pivot {idx_p} of its real embedding)")
        return
    ok_q, idx_q = _exact.positive_definite(q)
    step(
        claim,
        ok_q and gamma >= 0,
        "" if ok_q else f"(M − γI)ᴴP + P(M − γI) is not positive definite (pivot {idx_q})",
    )


@dataclass(frozen=True)
class RecheckResult:
    """The outcome of :func:`recheck`."""

    ok: bool
    problems: tuple[str, ...]
    proven: tuple[str, ...]

    def __bool__(self) -> bool:
        return self.ok


def recheck(certificate) -> RecheckResult:
    """Re-verify an exact certificate from its JSON alone.

    Parameters
    ----------
    certificate : dict or str or Certificate
        The ``exact`` part of a :class:`Certificate` (or the whole certificate, or its
        JSON text).

    Returns
    -------
    RecheckResult
        ``ok`` when the digest matches and every claim is proven again from the data.
    """
    if isinstance(certificate, Certificate):
        certificate = certificate.exact
    if isinstance(certificate, str):
        certificate = json.loads(certificate)
    if isinstance(certificate, dict) and "exact" in certificate and "format" not in certificate:
        certificate = certificate["exact"]
    if not isinstance(certificate, dict) or certificate.get("format") != CERTIFICATE_FORMAT:
        raise InputError(f"not a {CERTIFICATE_FORMAT} certificate")
    problems = []
    if certificate.get("digest") != _digest(certificate):
        problems.append("digest mismatch: the certificate was altered after it was issued")
    try:
        steps = _check_claims(certificate)["steps"]
    except (KeyError, ValueError, TypeError, ZeroDivisionError, IndexError) as err:
        problems.append(f"malformed certificate data: {err}")
        steps = []
    problems += [f"{s['claim']}: {s['why']}" for s in steps if not s["ok"]]
    proven = tuple(s["claim"] for s in steps if s["ok"])
    return RecheckResult(not problems and bool(steps), tuple(problems), proven)
