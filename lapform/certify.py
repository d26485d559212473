"""Stability certificates: python-control numerics and exact rational proofs.

:func:`certify` checks a :class:`~lapform.system.FormationSystem` numerically (poles,
Lyapunov matrix, DC gain, decay rate) and, with ``exact=True``, proves in rational
arithmetic that

1. L·1 = 0, L·ξ = 0 and rank L = n − 2 for the exact Laplacian (so ker L = S_ξ);
2. the deployed (rounded) gains give Re λ(D_f L_ff) > γ_f: a rational Hermitian P ≻ 0
   with (M − γ_f I)ᴴP + P(M − γ_f I) ≻ 0, M = D_f L_ff;
3. Re λ(H_ff) > γ_v likewise for the velocity consensus;
4. with ``sample_period=h``: both sampled loops are stable (see below);
5. a uniform feedback delay τ < τ_lo keeps both loops stable, with τ_lo a rational
   lower bound from rigorous eigenvalue enclosures (and τ < τ_lo for a given
   ``delay=τ``);

with every definiteness claim shown by exact symmetric elimination (Sylvester's
criterion). The exact certificate is plain JSON that :func:`recheck` verifies from
scratch, with a digest that exposes any edit.

Deployment models
-----------------
*Sampling.* Each robot is a single integrator ṗ = u whose command is held constant over
a period h (zero-order hold). Over one period p[k+1] = p[k] + h·u[k] exactly, the same
recursion as forward Euler, so the sampled formation loop is p_f[k+1] = (I − hM) p_f[k]
(+ leader terms) and the velocity loop v_f[k+1] = (I − hH_ff) v_f[k]; no discretisation
error is involved. Stability (spectral radius below 1) is shown by a Hermitian rational
P ≻ 0 with P − AᴴPA ≻ 0, A = I − hM, where h is the shortest decimal of the float given.
It holds iff h < min 2 Re λ/|λ|² (the numeric ``max_sample_period``).

*Delay.* The whole feedback term is delayed by one uniform τ,
ṗ_f(t) = v̂_f(t) − M p_f(t − τ) − …, and likewise for H_ff. Each mode obeys
s + λe^{−sτ} = 0, stable for every τ < (π/2 − |arg λ|)/|λ|; the condition is exact for
a diagonalisable M (``method.md``). The eigenvalues of the exact M are enclosed in
complex balls at a stated precision (``_exact.eigen_enclosures``): ``acb_mat.eig``'s
isolated enclosures when it can isolate them, which proves every eigenvalue simple and
so M diagonalisable; otherwise (a multiple eigenvalue or a Jordan block, as an
unweighted H_ff often has) the isolated roots of M's exact characteristic polynomial.
In that case diagonalisability is not shown and the claim rests on
det(sI + e^{−sτ}M) = Π(s + e^{−sτ}λ) (Schur form QᴴMQ = T): the delay equation
becomes triangular, each diagonal mode is a scalar s + λe^{−sτ} loop driven by modes
that decay, so the same condition holds for any M; the claim names which route was
used. The functional is evaluated on every ball in ``arb`` interval arithmetic and τ_lo
is a four-digit rational at or below the smallest lower endpoint.

References
----------
.. [1] R. Olfati-Saber and R. M. Murray, "Consensus problems in networks of agents with
   switching topology and time-delays", IEEE TAC 49(9), 2004.
.. [2] J. van der Hoeven and B. Mourrain, "Efficient certification of numeric solutions
   to eigenproblems", MACIS 2017 (the isolated enclosures of ``acb_mat.eig``).
.. [3] J. K. Hale and S. M. Verduyn Lunel, *Introduction to Functional Differential
   Equations*, Springer, 1993 (stability of linear delay equations from the roots of
   the characteristic function).
"""

from __future__ import annotations

import hashlib
import json
import time
import warnings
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
        The exact certificate (see :func:`recheck`), when asked for. Besides the
        Laplacian, gains and Lyapunov matrices it holds ``delay`` (``formation_bound``
        and ``velocity_bound``: the rational τ_lo of each loop, ``precision`` of the
        enclosures, the given ``tau`` or ``None``) and, with a sample period,
        ``sampled`` (``period`` h as an exact rational, ``P_formation`` /
        ``P_velocity``: the discrete Lyapunov matrices, ``None`` for a loop h does not
        suit, ``max_period``: the numeric limits quoted when it fails).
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
            lines.extend(self._deployment_lines())
        return "\n".join(lines)

    def _deployment_lines(self) -> list[str]:
        """One line on what the exact proof covers of the deployed, sampled, delayed loop."""
        steps = self.exact["steps"]
        parts = []
        sampled = self.exact.get("sampled")
        if sampled is not None:
            ok = all(s["ok"] for s in steps if s["claim"].startswith("sampled "))
            verdict = "proven stable" if ok else "NOT proven"
            parts.append(f"sampled at h = {sampled['period']} s {verdict}")
        delay = self.exact.get("delay")
        if delay is not None:
            ok = all(s["ok"] for s in steps if s["claim"].startswith("uniform delay"))
            tau = delay.get("tau")
            if ok:
                bounds = " / ".join(
                    f"{float(Fraction(delay[f'{loop}_bound'])):.4g} s ({loop})"
                    for loop in ("formation", "velocity")
                    if delay.get(f"{loop}_bound") is not None
                )
                given = "" if tau is None else f" (τ = {float(Fraction(tau)):.4g} s proven)"
                parts.append(f"uniform delay below {bounds} tolerated{given}")
            else:
                given = "" if tau is None else f" for τ = {float(Fraction(tau)):.4g} s"
                parts.append(f"delay tolerance NOT proven{given}")
        return ["  deployment (exact): " + "; ".join(parts)] if parts else []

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


def certify(
    system,
    *,
    exact: bool = False,
    gain_digits: int = 6,
    sample_period: float | None = None,
    delay: float | None = None,
) -> Certificate:
    """Certify a formation system's stability, numerically and (optionally) exactly.

    Parameters
    ----------
    system : FormationSystem or Scenario or str
        The closed loop (a scenario or built-in name is designed first).
    exact : bool
        Also prove the claims in exact rational arithmetic (see the module notes).
    gain_digits : int
        Decimal places the deployed gains are rounded to before the exact proof.
    sample_period : float, optional
        Loop period h (s) of a zero-order-hold / forward-Euler deployment: the exact
        proof then also shows both sampled loops I − hM and I − hH_ff stable. Needs
        ``exact=True`` (the numeric limit is :attr:`Certificate.max_sample_period`).
    delay : float, optional
        Uniform feedback delay τ (s): the exact delay claim then also shows τ < τ_lo.
        Needs ``exact=True`` (the numeric limit is :attr:`Certificate.delay_margin`).

    Returns
    -------
    Certificate
        ``stable=False`` with the offending eigenvalues for an unstable design; an
        exact proof that cannot be completed says which step failed.

    Raises
    ------
    InputError
        ``sample_period`` or ``delay`` not a positive finite number, or given without
        ``exact=True``.

    Notes
    -----
    The sampled-loop proof costs one k×k discrete Lyapunov solve and two exact
    eliminations of order 2k per loop (k followers); the delay bound one rigorous
    eigen-enclosure per loop, O(k³) ball operations at 128 bits, done when issuing and
    again when checking.

    Examples
    --------
    >>> import lapform
    >>> cert = lapform.certify(lapform.design("paper-six"), exact=True)
    >>> cert.stable, cert.exact_ok
    (True, True)
    >>> cert = lapform.certify(lapform.design("paper-six"), exact=True, sample_period=0.02)
    >>> cert.exact["sampled"]["period"], cert.exact_ok
    ('1/50', True)
    """
    from .gains._region import _positive
    from .system import FormationSystem, design

    sample_period = _positive(sample_period, "sample_period")
    delay = _positive(delay, "delay")
    numeric_limit = {"sample_period": "max_sample_period", "delay": "delay_margin"}
    for name, value in (("sample_period", sample_period), ("delay", delay)):
        if value is not None and not exact:
            raise InputError(
                f"{name}={value} is proven only by the exact certificate: pass exact=True "
                f"(the numeric limit is Certificate.{numeric_limit[name]})"
            )
    if not isinstance(system, FormationSystem):
        system = design(system)
    t0 = time.perf_counter()
    num = _numeric(system)
    t1 = time.perf_counter()
    exact_cert = None
    exact_ok = None
    if exact:
        exact_cert = _exact_certificate(system, num, gain_digits, sample_period, delay)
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


def _hermitian_rational(p: np.ndarray) -> list:
    """A numeric Hermitian matrix on a dyadic grid, as exact Gaussian-rational rows.

    Entries are rounded to multiples of 2⁻ᵉ with 2⁻ᵉ ≈ 1e-12·max|P|: small exact
    rationals, far below what could spoil the definiteness the Lyapunov matrix shows.
    """
    from . import _exact

    k = p.shape[0]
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


def _lyapunov_rational(m: np.ndarray, gamma: float) -> list:
    """A rational Hermitian P with (M − γ)ᴴP + P(M − γ) ≈ I."""
    k = m.shape[0]
    shifted = m - gamma * np.eye(k)
    p = scipy.linalg.solve_continuous_lyapunov(shifted.conj().T, np.eye(k))
    return _hermitian_rational((p + p.conj().T) / 2)


def _discrete_lyapunov_rational(a: np.ndarray) -> list | None:
    """A rational Hermitian P with P − AᴴPA ≈ I, or ``None`` when none is found."""
    k = a.shape[0]
    # solve_discrete_lyapunov(B, Q) solves B X Bᴴ − X + Q = 0; B = Aᴴ gives AᴴXA − X = −I.
    # Close to the period limit the solve is ill-conditioned; the exact check judges it.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", scipy.linalg.LinAlgWarning)
        p = scipy.linalg.solve_discrete_lyapunov(a.conj().T, np.eye(k))
    if not np.all(np.isfinite(p)):
        return None
    return _hermitian_rational((p + p.conj().T) / 2)


def _rational_below(bound, digits: int = 4) -> str:
    """A rational with ``digits`` significant decimals at or below a positive ``bound``."""
    x = Fraction(int(bound.p), int(bound.q))
    exp = int(np.floor(np.log10(float(x)))) - digits + 1
    step = Fraction(10) ** exp
    return str(Fraction(int(x / step)) * step)  # int() floors a positive Fraction


#: Working precision (bits) of the eigenvalue enclosures behind the delay bound.
DELAY_PRECISION = 128


def _exact_certificate(
    system, num: dict, gain_digits: int, sample_period: float | None, delay: float | None
) -> dict:
    from . import _exact
    from .gains._region import spectrum_limits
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
    lam_rounded = np.linalg.eigvals(m_num)
    margin_rounded = float(lam_rounded.real.min())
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
    if sample_period is not None:
        data["sampled"] = _sampled_data(
            sample_period,
            m_num,
            hff.astype(complex),
            {
                "formation": spectrum_limits(lam_rounded)["max_sample_period"],
                "velocity": num["limits"]["velocity"]["max_sample_period"],
            },
        )
    data["delay"] = _delay_data(data, delay)
    checked = _check_claims(data)
    steps.extend(checked["steps"])
    data["digest"] = _digest(data)
    return data


def _sampled_data(h: float, m: np.ndarray, hff: np.ndarray, limits: dict) -> dict:
    """The sampled-loop part of a certificate: h exactly, and a Lyapunov P per loop.

    A loop whose numeric largest safe period is at or below h gets no P (its claim then
    fails with that period quoted); ``max_period`` keeps those numbers for the message.
    """
    from . import _exact

    period = _exact.rational(h)
    hq = float(Fraction(int(period.p), int(period.q)))
    out: dict = {
        "model": "zero-order hold on single integrators (= forward Euler): x[k+1] = (I − hM) x[k]",
        "period": str(period),
        "max_period": {name: float(v) for name, v in limits.items()},
    }
    for name, mat in (("formation", m), ("velocity", hff)):
        p = None
        if hq < limits[name]:
            p = _discrete_lyapunov_rational(np.eye(mat.shape[0]) - hq * mat)
        out[f"P_{name}"] = None if p is None else [[_pair(q) for q in row] for row in p]
    return out


def _delay_data(data: dict, delay: float | None) -> dict:
    """The delay part of a certificate: a short rational τ_lo per loop (``None`` if none)."""
    from . import _exact

    _, m, hff = _exact_loops(data)
    out: dict = {
        "model": "uniform delay τ on the whole feedback term: ẋ(t) = −M x(t − τ) + …",
        "precision": DELAY_PRECISION,
        "tau": None if delay is None else str(_exact.rational(delay)),
    }
    for name, mat in (("formation", m), ("velocity", hff)):
        bound = None
        if mat is not None:
            try:
                lower, _ = _exact.delay_lower_bound(mat, DELAY_PRECISION)
            except ValueError:
                lower = None
            if lower is not None and lower > 0:
                bound = _rational_below(lower)
        out[f"{name}_bound"] = bound
    return out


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
    block, m, hff = _exact_loops(data)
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
    k = len(f)
    _definite_claim(
        step,
        m,
        data.get("P_formation"),
        data["formation_bound"],
        "formation: Re λ(D_f L_ff) > {γ}: P ≻ 0 and (M − γI)ᴴP + P(M − γI) ≻ 0, M = D_f L_ff",
    )
    if hff is not None:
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
    loops = {"formation": ("D_f L_ff", m), "velocity": ("H_ff", hff)}
    if "sampled" in data:
        _sampled_claims(step, data["sampled"], loops)
    if "delay" in data:
        _delay_claims(step, data["delay"], loops)
    return {"steps": steps}


def _exact_loops(data: dict) -> tuple:
    """The exact loop matrices of a certificate body.

    Returns
    -------
    block : fmpq_mat
        The real embedding of L_ff.
    m : list of list of (fmpq, fmpq)
        M = D_f L_ff (row r of L_ff scaled by the follower's gain d_r).
    hff : list of list of (fmpq, fmpq) or None
        H_ff, when the certificate has it.
    """
    from . import _exact

    n = int(data["n"])
    lead = {int(v) for v in data["leaders"]}
    f = [v for v in range(n) if v not in lead]
    edges = np.array(data["edges"], dtype=np.int64).reshape(-1, 2)
    w = [(_exact.parse(a), _exact.parse(b)) for a, b in data["weights"]]
    d = [(_exact.parse(a), _exact.parse(b)) for a, b in data["gains"]]
    block = _exact.follower_block(n, f, edges[:, 0], edges[:, 1], w)
    lff = _exact.unembed(block)
    k = len(f)
    m = [[_mul(d[f[r]], lff[r][c]) for c in range(k)] for r in range(k)]
    hff = None
    if "H_ff" in data:
        hff = [[(_exact.parse(v), _exact.ZERO) for v in row] for row in data["H_ff"]]
    return block, m, hff


def _sampled_claims(step, sampled: dict, loops: dict) -> None:
    """ρ(I − hM) < 1 for each loop: P ≻ 0 and P − AᴴPA ≻ 0 on the real embeddings."""
    from . import _exact

    h = _exact.parse(sampled["period"])
    for name, (label, mat) in loops.items():
        if mat is None:
            continue
        claim = (
            f"sampled {name} loop at h = {h} s (zero-order hold / forward Euler) is stable: "
            f"P ≻ 0 and P − AᴴPA ≻ 0, A = I − h·{label}"
        )
        hmax = sampled.get("max_period", {}).get(name)
        if hmax is None:
            limit = "the certificate does not record the largest safe sample period"
            near = limit
        else:
            limit = (
                f"the largest safe sample period of the {name} loop is {hmax:.4g} s "
                f"(min 2 Re λ/|λ|²)"
            )
            near = (
                f"h is {_float(h) / hmax:.1%} of the largest safe sample period of the {name} "
                f"loop ({hmax:.4g} s), so close that the Lyapunov matrix is too "
                f"ill-conditioned to round to a proof: take a slightly smaller h"
            )
        if not h > 0:
            step(claim, False, f"the sample period {h} is not positive")
            continue
        p_data = sampled.get(f"P_{name}")
        if p_data is None:
            step(
                claim,
                False,
                f"h = {_float(h):.4g} s is at or beyond the limit: {limit}; sample faster, "
                f"h < {hmax:.4g} s"
                if hmax is not None
                else f"no Lyapunov matrix: {limit}",
            )
            continue
        k = len(mat)
        one = _exact.flint.fmpq(1)
        a = [
            [
                ((one if r == c else _exact.ZERO) - h * mat[r][c][0], -h * mat[r][c][1])
                for c in range(k)
            ]
            for r in range(k)
        ]
        emb_a = _exact.embed(a)
        emb_p = _exact.embed(
            [[(_exact.parse(x), _exact.parse(y)) for x, y in row] for row in p_data]
        )
        ok_p, idx_p = _exact.positive_definite(emb_p)
        if not ok_p:
            step(claim, False, f"P is not positive definite (pivot {idx_p}); {near}")
            continue
        ok_q, idx_q = _exact.positive_definite(emb_p - emb_a.transpose() * emb_p * emb_a)
        step(claim, ok_q, f"P − AᴴPA is not positive definite (pivot {idx_q}); {near}")


def _delay_claims(step, delay: dict, loops: dict) -> None:
    """τ_lo ≤ min (π/2 − |arg λ|)/|λ| from rigorous enclosures, and τ < τ_lo if given."""
    from . import _exact

    prec = int(delay["precision"])
    if not 53 <= prec <= 4096:
        raise ValueError(f"delay precision {prec} bits is outside 53..4096")
    tau = None if delay.get("tau") is None else _exact.parse(delay["tau"])
    for name, (label, mat) in loops.items():
        if mat is None:
            continue
        text = delay.get(f"{name}_bound")
        bound = None if text is None else _exact.parse(text)
        shown = "none" if bound is None else f"{bound} s (≈ {_float(bound):.4g} s)"
        claim = f"uniform delay τ < τ_lo = {shown} keeps the {name} loop stable"
        given = "" if tau is None else f"; the given τ = {tau} s is below it"
        try:
            lower, isolated = _exact.delay_lower_bound(mat, prec)
        except ValueError as err:
            why = f"the eigenvalues of {label} cannot be enclosed at {prec} bits: {err}"
            step(claim + given, False, why)
            continue
        how = (
            f"the {len(mat)} isolated (simple) eigenvalue enclosures of {label}"
            if isolated
            else f"the isolated roots of the exact characteristic polynomial of {label} "
            f"(a multiple eigenvalue: diagonalisability not needed, see the module notes)"
        )
        claim += f" (τ_lo ≤ min (π/2 − |arg λ|)/|λ| over {how}, arb {prec} bits){given}"
        if not lower > 0:
            step(
                claim,
                False,
                f"an eigenvalue enclosure of {label} reaches |arg λ| ≥ π/2: no positive delay "
                f"bound (the loop is not stable, or the enclosures are too wide)",
            )
        elif bound is None or not 0 < bound <= lower:
            step(
                claim,
                False,
                f"τ_lo is not a positive lower bound: the enclosures give {_float(lower):.6g} s",
            )
        elif tau is not None and not tau < bound:
            step(
                claim,
                False,
                f"τ = {_float(tau):.4g} s is not below the proven delay bound τ_lo = "
                f"{_float(bound):.4g} s of the {name} loop: reduce the delay below that"
                + (
                    " or scale the gains D down (τ_lo grows like 1/s)"
                    if name == "formation"
                    else ""
                ),
            )
        else:
            step(claim, True)


def _float(q) -> float:
    return float(Fraction(int(q.p), int(q.q)))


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
