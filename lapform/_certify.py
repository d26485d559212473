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
scratch. Its SHA-256 digest covers every field, the claim texts (``steps``) included,
and :meth:`Certificate.to_dict` adds a second digest over the numeric figures around it;
a digest only shows a naive edit, so :func:`recheck` also re-proves every claim and
compares every stored claim and number with what it re-proves (see its notes).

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
s + λe^{−sτ} = 0, stable for every τ < (π/2 − |arg λ|)/|λ| [1]_; the condition is exact
for any M (:ref:`concepts-deployment`). The eigenvalues of the exact M are enclosed in
complex balls at a stated precision (``_exact.eigen_enclosures``): ``acb_mat.eig``'s
isolated enclosures when it can isolate them [2]_, which proves every eigenvalue simple and
so M diagonalisable; otherwise (a multiple eigenvalue or a Jordan block, as an
unweighted H_ff often has) the isolated roots of M's exact characteristic polynomial.
In that case diagonalisability is not shown and the claim rests on
det(sI + e^{−sτ}M) = Π(s + e^{−sτ}λ) (Schur form QᴴMQ = T): the delay equation
becomes triangular, each diagonal mode is a scalar s + λe^{−sτ} loop driven by modes
that decay, so the same condition holds for any M [3]_; the claim names which route was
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

import copy
import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import scipy.linalg

from .exceptions import InputError

__all__ = ["Certificate", "RecheckResult", "certify", "recheck"]

#: The format of the certificates :func:`certify` issues. Version 2 (over 1): the digest
#: covers the claims (``steps``), ``numeric_gains`` holds the designed gains the numeric
#: figures are of, ``sampled.max_period`` comes from the rigorous enclosures, and the
#: whole certificate (:meth:`Certificate.to_dict`) carries a digest of its own.
CERTIFICATE_FORMAT = "lapform-certificate/2"
#: Older formats :func:`recheck` still reads, saying so in its result.
OLD_CERTIFICATE_FORMATS = ("lapform-certificate/1",)
_FORMATS = (CERTIFICATE_FORMAT, *OLD_CERTIFICATE_FORMATS)

#: The relative difference :func:`recheck` accepts between a numeric figure (a float
#: from numpy / python-control: the margins, deployment limits, decay rate, poles, and
#: ``sampled.max_period`` of the old format) and its rigorous value: the four
#: significant digits the summaries print. Floating point gets an eigenvalue of
#: multiplicity m only to about eps^(1/m) (1e-4 at m = 4, measured 3.5e-5 for an
#: unweighted H_ff), so a loop whose characteristic polynomial has a root of
#: multiplicity m >= 5 is allowed 4·eps^(1/m) instead (3e-3 at m = 5, 0.1 at m = 10).
NUMERIC_RTOL = 1e-3
#: The float machine epsilon (the multiplicity-m allowance is 4·EPS^(1/m)).
EPS = float(np.finfo(float).eps)
#: The same for ``sampled.max_period``, which :func:`certify` takes from the rigorous
#: enclosures themselves (their width at 128 bits is far below it).
EXACT_RTOL = 1e-9
#: The relative rounding of τ_lo: a four-significant-digit rational at or below the
#: rigorous lower bound is at least (1 − 10⁻³) times it (the margin covers float rounding).
BOUND_RTOL = 1.001e-3

SAMPLED_MODEL = "zero-order hold on single integrators (= forward Euler): x[k+1] = (I − hM) x[k]"
DELAY_MODEL = "uniform delay τ on the whole feedback term: ẋ(t) = −M x(t − τ) + …"
ROBUST_MODEL = "relative gain errors d_i -> d_i(1 + δ_i), complex, |δ_i| <= ε, every follower"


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
        AᵀP + PA + I = 0, or ``None`` entries when unstable; ``method``: the whole
        loop's equation (python-control, up to ``WHOLE_LOOP_MAX`` followers) or one per
        block of the block-triangular loop (larger teams; the transient bound then comes
        from a composite Lyapunov function, see ``_by_blocks``).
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
        suit, ``max_period``: each loop's min 2 Re λ/|λ|² from the rigorous enclosures
        of its exact matrix, quoted when it fails). ``gains`` are the deployed gains,
        rounded to ``gain_digits`` decimals; ``numeric_gains`` the designed ones the
        numeric figures are of (the shortest decimals of their floats).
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

    @property
    def lyapunov_ok(self) -> bool | None:
        """Whether the numeric Lyapunov matrix shows P ≻ 0 and AᴴP + PA ≺ 0 (``None``
        when none was computed). False on a stable but very ill-conditioned loop, whose
        P is lost in roundoff: the verdict then rests on the eigenvalues alone."""
        lo, top = self.lyapunov.get("min_eig_P"), self.lyapunov.get("max_eig_AtP_PA")
        if lo is None or top is None:
            return None
        return bool(lo > 0 and top < 0)

    def __bool__(self) -> bool:
        return self.stable and self.exact_ok is not False

    def summary(self) -> str:
        """What was shown, numerically and exactly."""
        verdict = "STABLE" if self.stable else "NOT STABLE"
        lines = [
            f"certificate: {verdict} (numeric: {len(self.poles)} follower poles, "
            + (
                "python-control)"
                if str(self.lyapunov.get("method", "whole")).startswith("whole")
                else "from the two blocks of the block-triangular loop)"
            ),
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
            how = ly.get("method", "whole loop (control.lyap)")
            label = "control.lyap" if how.startswith("whole") else "per block, scipy"
            if self.lyapunov_ok:
                lines.append(
                    f"  Lyapunov ({label}): P ≻ 0 (min eig {ly['min_eig_P']:.3g}), AᵀP + PA ≺ 0 "
                    f"(max eig {ly['max_eig_AtP_PA']:.3g}), residual {ly['residual']:.1e}"
                )
            else:
                lines.append(
                    f"  Lyapunov ({label}) FAILED in floating point: min eig P "
                    f"{ly['min_eig_P']:.3g}, max eig AᵀP + PA {ly['max_eig_AtP_PA']:.3g}, "
                    f"residual {ly['residual']:.1e}; the loop is too ill-conditioned for a "
                    f"numeric Lyapunov proof, the verdict rests on the eigenvalues"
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
        """JSON-safe form (the exact certificate included as is).

        With an exact part it also holds ``digest``: the SHA-256 of every other field
        (the exact part, with its own digest, included), so that :func:`recheck` of the
        whole certificate shows an edited figure; an infinite figure counts as ``null``
        (as ``report.json`` writes it). The dicts are copies: editing them leaves the
        certificate as it is.
        """
        out = {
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
        out = copy.deepcopy(out)
        if self.exact is not None:
            out["digest"] = _whole_digest(out)
        return out


#: Exact proofs above this many followers are announced with their time estimate.
EXACT_WARN_FOLLOWERS = 60
#: Most decimal places the gains may be rounded to for the exact proof (a float has 17
#: significant digits; 30 places keep gains down to 1e-13 to that accuracy).
MAX_GAIN_DIGITS = 30
#: Measured seconds of an exact certificate of 60 followers (random team, one core);
#: the proof's exact LDLᵀ of two k × k Hermitian rationals grows like k⁴ in practice.
EXACT_SECONDS_AT_60 = 90.0


def exact_time_estimate(k: int) -> float:
    """Seconds an exact certificate of k followers is expected to take (order of magnitude)."""
    return EXACT_SECONDS_AT_60 * (k / 60) ** 4


#: Largest follower count certified through the whole loop's state space (python-control
#: poles, one Lyapunov equation of size 4k, DC gain); above it the two blocks of the
#: block-triangular loop are certified on their own (a measured crossover: at k = 300 the
#: whole loop takes about 10 s, the blocks under 1 s).
WHOLE_LOOP_MAX = 120


def _numeric(system) -> dict:
    b = system.blocks(sparse=False)
    m = b["D_f"][:, None] * b["L_ff"]
    lam_f = np.linalg.eigvals(m)
    lam_v = np.linalg.eigvals(b["H_ff"])
    k = system.followers.size
    whole = k <= WHOLE_LOOP_MAX
    if whole:
        import control

        sys_ss = system.to_statespace()
        poles = np.asarray(control.poles(sys_ss))
    else:
        # the real form of the block-triangular loop: −λ and its conjugate for every
        # eigenvalue of D_f L_ff, and each eigenvalue of the real H_ff twice
        poles = np.concatenate([-lam_f, -lam_f.conj(), -lam_v, -lam_v])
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
        "lyapunov": {
            "min_eig_P": None,
            "max_eig_AtP_PA": None,
            "residual": None,
            "method": "whole loop (control.lyap)" if whole else "per block (scipy)",
        },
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
    if whole:
        out.update(_whole_loop(system, sys_ss))
    else:
        out.update(_by_blocks(system, m, b))
    return out


def _whole_loop(system, sys_ss) -> dict:
    """Lyapunov matrix and DC gain of the follower loop's real state space."""
    import control

    a = np.asarray(sys_ss.A)
    p = control.lyap(a.T, np.eye(a.shape[0]))
    p = (p + p.T) / 2
    q = a.T @ p + p @ a
    eig_p = np.linalg.eigvalsh(p)
    out = {
        "lyapunov": {
            "min_eig_P": float(eig_p[0]),
            "max_eig_AtP_PA": float(np.linalg.eigvalsh((q + q.T) / 2)[-1]),
            "residual": float(np.abs(q + np.eye(a.shape[0])).max()),
            "method": "whole loop (control.lyap)",
        }
    }
    # AᵀP + PA = −I  ⇒  d/dt xᵀPx = −|x|² <= −xᵀPx / λmax(P)
    if eig_p[0] > 0:
        out["transient_bound"] = (
            float(np.sqrt(eig_p[-1] / eig_p[0])),
            float(1.0 / (2 * eig_p[-1])),
        )
    k = system.followers.size
    gain = np.asarray(control.dcgain(sys_ss))
    ssm = system.steady_state_map()
    target = np.block([[ssm.real, -ssm.imag], [ssm.imag, ssm.real]])
    pos_cols = [0, 1, 4, 5]  # Re p_l, Im p_l among [Re p, Re v, Im p, Im v]
    out["dcgain_error"] = float(np.abs(gain[:, pos_cols] - target).max()) if k else 0.0
    return out


def _by_blocks(system, m, b) -> dict:
    """Lyapunov matrices of the two blocks, a composite one for the loop, the DC gain.

    With A_bᴴ P_b + P_b A_b = −I for A_1 = −D_f L_ff and A_2 = −H_ff (complex
    Bartels-Stewart, k × k each instead of one 4k × 4k real equation), V = pᴴP_1p +
    c·γᴴP_2γ with c = 2‖P_1‖² + 1/2 gives V̇ <= −(|p|² + |γ|²)/2 along
    ṗ = −M p + γ, γ̇ = −H γ (Young's inequality on the coupling 2 Re pᴴP_1γ), so
    ‖x(t)‖ <= K e^{−t / (4 λmax(P))} ‖x(0)‖ with P = diag(P_1, c P_2) and
    K = sqrt(λmax(P) / λmin(P)). The DC gain from the leaders' positions is
    −M⁻¹ D_f L_fl, solved through M and compared with −L_ff⁻¹ L_fl.
    """
    import scipy.linalg

    mins, maxq, resid, tops = [], [], [], []
    for a in (-m, -b["H_ff"].astype(complex)):
        k = a.shape[0]
        p = scipy.linalg.solve_continuous_lyapunov(a.conj().T, -np.eye(k))
        p = (p + p.conj().T) / 2
        q = a.conj().T @ p + p @ a
        ev = np.linalg.eigvalsh(p)
        mins.append(float(ev[0]))
        tops.append(float(ev[-1]))
        maxq.append(float(np.linalg.eigvalsh((q + q.conj().T) / 2)[-1]))
        resid.append(float(np.abs(q + np.eye(k)).max()))
    c = 2 * tops[0] ** 2 + 0.5
    lo, hi = min(mins[0], c * mins[1]), max(tops[0], c * tops[1])
    ssm = system.steady_state_map()
    # an LU solve: an ill-conditioned M shows in dcgain_error, not as a LinAlgWarning
    lu = scipy.linalg.lu_factor(m, check_finite=False)
    gain = -scipy.linalg.lu_solve(lu, b["D_f"][:, None] * b["L_fl"], check_finite=False)
    return {
        "lyapunov": {
            "min_eig_P": min(mins),
            "max_eig_AtP_PA": max(maxq),
            "residual": max(resid),
            "method": "per block (scipy Bartels-Stewart on D_f L_ff and H_ff)",
        },
        "transient_bound": (float(np.sqrt(hi / lo)), float(1.0 / (4 * hi))) if lo > 0 else None,
        "dcgain_error": float(np.abs(gain - ssm).max()),
    }


def _as_system(system, gains, velocity_laplacian, leaders):
    """The FormationSystem that :func:`certify` certifies (see its ``system``)."""
    import scipy.sparse as sp

    from .system import FormationSystem, design
    from .weights import ComplexLaplacian

    parts = {"gains": gains, "velocity_laplacian": velocity_laplacian, "leaders": leaders}
    given = [name for name, value in parts.items() if value is not None]
    matrix = isinstance(system, ComplexLaplacian | np.ndarray | list | tuple) or sp.issparse(system)
    if not matrix:
        if given:
            what = "system" if isinstance(system, FormationSystem) else "scenario"
            raise InputError(
                f"{', '.join(given)} given with a {what}, which carries its own; pass them "
                f"only with a Laplacian: certify(L, gains, velocity_laplacian)"
            )
        return system if isinstance(system, FormationSystem) else design(system)
    missing = [name for name in ("gains", "velocity_laplacian") if parts[name] is None]
    if missing:
        from ._validation import _given

        raise InputError(
            f"certify got a Laplacian ({_given(system)}) but no {' or '.join(missing)}: "
            f"pass certify(L, gains, velocity_laplacian) or "
            f"certify(lapform.FormationSystem(L, gains, H))"
        )
    return FormationSystem(system, gains, velocity_laplacian, leaders)


def certify(
    system,
    gains=None,
    velocity_laplacian=None,
    *,
    leaders=None,
    exact: bool = False,
    gain_digits: int = 6,
    sample_period: float | None = None,
    delay: float | None = None,
    relative_error: float | None = None,
    robot=None,
) -> Certificate:
    """Certify a formation system's stability, numerically and (optionally) exactly.

    Parameters
    ----------
    system : FormationSystem or Scenario or str, or the Laplacian L
        The closed loop (a scenario or built-in name is designed first), or its position
        Laplacian as a :class:`~lapform.ComplexLaplacian`, an (n, n) array_like or a
        ``scipy.sparse`` matrix, with ``gains`` and ``velocity_laplacian``:
        ``certify(L, d, H)`` is ``certify(FormationSystem(L, d, H, leaders))``.
    gains : GainDesign or array_like of complex, shape (n,), optional
        The gains d (leaders' entries 1), when ``system`` is a Laplacian.
    velocity_laplacian : (n, n) array_like, scipy.sparse matrix or graph-like, optional
        The real velocity Laplacian H (or the velocity graph), when ``system`` is a
        Laplacian.
    leaders : pair of int, optional
        The leaders of a plain-matrix L (default (0, 1); a ComplexLaplacian knows its
        own).
    exact : bool
        Also prove the claims in exact rational arithmetic (see the module notes).
    gain_digits : int
        Decimal places (0 to MAX_GAIN_DIGITS = 30) the deployed gains are rounded to
        before the exact proof.
    sample_period : float, optional
        Loop period h (s) of a zero-order-hold / forward-Euler deployment: the exact
        proof then also shows both sampled loops I − hM and I − hH_ff stable. Needs
        ``exact=True`` (the numeric limit is :attr:`Certificate.max_sample_period`).
    delay : float, optional
        Uniform feedback delay τ (s): the exact delay claim then also shows τ < τ_lo.
        Needs ``exact=True`` (the numeric limit is :attr:`Certificate.delay_margin`).
    relative_error : float, optional
        ε in [0, 1): the exact proof then also shows Re λ((I + Δ)D_f L_ff) > γ for every
        complex diagonal Δ with |δ_i| <= ε, the loop every per-robot relative gain
        error of at most ε gives (see :func:`~lapform.robust_margin`). Needs
        ``exact=True``; ε is taken as its shortest decimal (0.01 as 1/100).
    robot : Robot or dict, optional
        The robots the loop runs on (:class:`~lapform.Robot`, or the table of its
        limits): ``sample_period`` and ``delay`` default to ``robot.sample_period``
        and ``robot.delay`` (a robot whose delay is 0 asks for no delay claim). Their
        proof needs ``exact=True``.

    Returns
    -------
    Certificate
        ``stable=False`` with the offending eigenvalues for an unstable design; an
        exact proof that cannot be completed says which step failed.

    Raises
    ------
    InputError
        A Laplacian without ``gains`` or ``velocity_laplacian``, or those (or
        ``leaders``) given with a system, scenario or name, which carries its own; a
        malformed L, d or H (see :class:`~lapform.FormationSystem`);
        ``sample_period`` or ``delay`` not a positive finite number, or given without
        ``exact=True``; ``exact`` not a bool, ``gain_digits`` not an integer from 0 to
        MAX_GAIN_DIGITS; a team of more than ``DENSE_SYSTEM_MAX`` followers; ``robot``
        not a Robot (or a valid table), or a ``sample_period`` or ``delay`` given with it
        that differs from the robot's (the message names both).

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

    The period and delay of the robots the loop runs on:

    >>> robot = lapform.Robot(sample_period=0.02, max_speed=1.0, delay=0.01)
    >>> cert = lapform.certify(lapform.design("paper-six"), exact=True, robot=robot)
    >>> cert.exact["sampled"]["period"], cert.exact["delay"]["tau"], cert.exact_ok
    ('1/50', '1/100', True)

    The same loop from plain arrays (numeric only: an exact proof needs the shape ξ,
    which a :class:`~lapform.ComplexLaplacian` carries):

    >>> s = lapform.design("paper-six")
    >>> lapform.certify(s.L, s.d, s.H).stable
    True
    """
    from ._validation import as_bool, as_int
    from .gains._region import _positive
    from .system import DENSE_SYSTEM_MAX

    exact = as_bool(exact, "exact")
    gain_digits = as_int(gain_digits, "gain_digits", minimum=0, maximum=MAX_GAIN_DIGITS)
    sample_period = _positive(sample_period, "sample_period")
    delay = _positive(delay, "delay")
    source = {"sample_period": "sample_period", "delay": "delay"}
    if robot is not None:
        sample_period, delay = _robot_deployment(robot, sample_period, delay)
        source = {name: f"robot.{name}" for name in source}
    if relative_error is not None:
        from .gains._robust import check_relative_error

        relative_error = check_relative_error(relative_error)
    numeric_limit = {
        "sample_period": "max_sample_period",
        "delay": "delay_margin",
        "relative_error": "robust margin, lapform.robust_margin",
    }
    for name, value in (
        ("sample_period", sample_period),
        ("delay", delay),
        ("relative_error", relative_error),
    ):
        if value is not None and not exact:
            given = f"{name}={value}"
            if source.get(name, name) != name:
                given += f" (from {source[name]})"
            raise InputError(
                f"{given} is proven only by the exact certificate: pass exact=True "
                f"(the numeric limit is "
                + ("" if name == "relative_error" else "Certificate.")
                + f"{numeric_limit[name]})"
            )
    system = _as_system(system, gains, velocity_laplacian, leaders)
    if system.followers.size > DENSE_SYSTEM_MAX:
        raise InputError(
            f"the certificate works on dense {system.followers.size} x "
            f"{system.followers.size} follower blocks (O(k³) time, 16·k² bytes each), more "
            f"than its limit of {DENSE_SYSTEM_MAX} followers; use system.margins() for the "
            f"block-wise spectrum of a team this large"
        )
    t0 = time.perf_counter()
    num = _numeric(system)
    t1 = time.perf_counter()
    exact_cert = None
    exact_ok = None
    if exact:
        k = system.followers.size
        if k > EXACT_WARN_FOLLOWERS:
            import warnings

            from .exceptions import LapformWarning

            minutes = exact_time_estimate(k) / 60
            warnings.warn(
                f"the exact proof of {k} followers is estimated at about {minutes:.0f} min "
                f"(it grows like k⁴: about {EXACT_SECONDS_AT_60:g} s at 60 followers); the "
                f"numeric certificate is already done",
                LapformWarning,
                stacklevel=2,
            )
        exact_cert = _exact_certificate(
            system, num, gain_digits, sample_period, delay, relative_error
        )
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


def _robot_deployment(robot, sample_period, delay) -> tuple[float, float | None]:
    """``(sample_period, delay)`` of :func:`certify` with a robot: the robot's, which a
    given value must equal (a robot's delay of 0 is no delay claim: ``None``)."""
    from .deploy import _as_robot

    robot = _as_robot(robot)
    wanted = {"sample_period": robot.sample_period, "delay": robot.delay or None}
    for name, value in (("sample_period", sample_period), ("delay", delay)):
        mine = wanted[name]
        if value is not None and value != mine:
            has = f"{getattr(robot, name):g} s"
            raise InputError(
                f"{name}={value:g} contradicts the robot's {name} = {has}"
                + (" (its commands act at once: no delay)" if mine is None else "")
                + f": drop {name}= to take the robot's, or pass a Robot with {name}={value:g}"
            )
    return wanted["sample_period"], wanted["delay"]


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


def _stein(a: np.ndarray) -> np.ndarray:
    """The X with AᴴXA − X = −I, from the complex Schur form A = U T Uᴴ.

    With Y = UᴴXU the equation reads TᴴYT − Y = −I, and T is upper triangular, so column
    j of Y solves the lower-triangular (t_jj Tᴴ − I) y_j = −e_j − Tᴴ Σ_{l<j} t_lj y_l:
    O(k³) in all. Close to the period limit the equation is ill-conditioned and the
    result may be inaccurate (the exact check judges it); unlike
    ``scipy.linalg.solve_discrete_lyapunov``, no step warns about that, so no
    process-wide warnings filter (which is not thread-safe) is needed to keep it quiet.
    LinAlgError when some t_ii·conj(t_jj) = 1 (no unique solution).
    """
    t, u = scipy.linalg.schur(np.asarray(a, dtype=complex), output="complex")
    k = t.shape[0]
    th = t.conj().T
    eye = np.eye(k)
    y = np.zeros((k, k), dtype=complex)
    for j in range(k):
        rhs = -eye[:, j] - th @ (y[:, :j] @ t[:j, j])
        y[:, j] = scipy.linalg.solve_triangular(t[j, j] * th - eye, rhs, lower=True)
    return u @ y @ u.conj().T


def _discrete_lyapunov_rational(a: np.ndarray) -> list | None:
    """A rational Hermitian P with P − AᴴPA ≈ I, or ``None`` when none is found."""
    p = _stein(a)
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
    system,
    num: dict,
    gain_digits: int,
    sample_period: float | None,
    delay: float | None,
    relative_error: float | None = None,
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
    data["numeric_gains"] = [_pair(_exact.gaussian(complex(z))) for z in system.d]

    rounded = np.array([_exact.to_complex(q) for q in gains])
    b = system.blocks(sparse=False)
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
    _, m_exact, h_exact = _exact_loops(data)
    spectra = _Spectra({"formation": m_exact, "velocity": h_exact}, DELAY_PRECISION)
    if sample_period is not None:
        data["sampled"] = _sampled_data(
            sample_period,
            m_num,
            hff.astype(complex),
            {
                "formation": spectrum_limits(lam_rounded)["max_sample_period"],
                "velocity": num["limits"]["velocity"]["max_sample_period"],
            },
            spectra,
        )
    data["delay"] = _delay_data(delay, spectra)
    if relative_error is not None:
        data["robust"] = _robust_data(m_num, relative_error)
    checked = _check_claims(data)
    steps.extend(checked["steps"])
    data["digest"] = _digest(data)
    return data


def _sampled_data(
    h: float, m: np.ndarray, hff: np.ndarray, limits: dict, spectra: _Spectra
) -> dict:
    """The sampled-loop part of a certificate: h exactly, and a Lyapunov P per loop.

    ``max_period`` holds each loop's largest safe period min 2 Re λ/|λ|², the float
    nearest the rigorous interval of the exact matrix's enclosures (``None`` when they
    cannot be computed; ``limits``, the numeric values, then decide). A loop whose
    largest safe period is at or below h gets no P (its claim then fails with that
    period quoted).
    """
    from . import _exact

    period = _exact.rational(h)
    hq = float(Fraction(int(period.p), int(period.q)))
    out: dict = {
        "model": SAMPLED_MODEL,
        "period": str(period),
        "max_period": {name: spectra.max_period(name) for name in _LOOPS},
    }
    for name, mat in (("formation", m), ("velocity", hff)):
        p = None
        limit = out["max_period"][name]
        if hq < (limits[name] if limit is None else limit):
            p = _discrete_lyapunov_rational(np.eye(mat.shape[0]) - hq * mat)
        out[f"P_{name}"] = None if p is None else [[_pair(q) for q in row] for row in p]
    return out


def _delay_data(delay: float | None, spectra: _Spectra) -> dict:
    """The delay part of a certificate: a short rational τ_lo per loop (``None`` if none)."""
    from . import _exact

    out: dict = {
        "model": DELAY_MODEL,
        "precision": spectra.prec,
        "tau": None if delay is None else str(_exact.rational(delay)),
    }
    for name in _LOOPS:
        lower = spectra.delay_lower(name)
        out[f"{name}_bound"] = None if lower is None or not lower > 0 else _rational_below(lower)
    return out


def _robust_data(m: np.ndarray, eps: float) -> dict:
    """The robust part of a certificate: ε, and P, t, γ and a diagonal scaling S with
    M̂ᴴP + PM̂ − 2γP − tP² − (ε²/t)M̂ᴴM̂ ≻ 0 for M̂ = S⁻¹MS (see
    :func:`~lapform.gains._robust.riccati_data` and ``lyapunov_bound``, the better of
    the two); P, t and γ are None where the numeric bound is not positive, and S is
    None when it is the identity."""
    from .gains._robust import RICCATI_MAX_FOLLOWERS, lyapunov_data, riccati_data

    eps_q = Fraction(repr(float(eps)))
    out: dict = {
        "model": ROBUST_MODEL,
        "relative_error": str(eps_q),
        "bound": None,
        "t": None,
        "P": None,
        "scaling": None,
    }
    bound, p, t = lyapunov_data(m, float(eps_q))
    scaling = None
    if m.shape[0] <= RICCATI_MAX_FOLLOWERS:
        r_bound, r_p, r_s = riccati_data(m, float(eps_q))
        if r_bound > bound:
            bound, p, t, scaling = r_bound, r_p, 1.0, r_s
    if not bound > 0 or p is None:
        return out
    out["bound"] = _rational_bound(bound)
    out["t"] = str(Fraction(t).limit_denominator(10**9)) if t > 0 else "0"
    out["P"] = [[_pair(q) for q in row] for row in _hermitian_rational(p)]
    if scaling is not None and not np.all(scaling == 1.0):
        out["scaling"] = [str(Fraction(float(v))) for v in scaling]
    return out


def _digest(data: dict) -> str:
    """The SHA-256 digest of an exact certificate's body, by the rule of its format.

    ``lapform-certificate/2``: every field but ``digest``, the claims (``steps``)
    included, as canonical JSON (sorted keys, no spaces, an infinite or undefined float
    as ``null``). ``lapform-certificate/1`` left out ``steps`` and kept floats as
    ``json.dumps`` writes them.
    """
    if data.get("format") in OLD_CERTIFICATE_FORMATS:
        body = {k: v for k, v in data.items() if k not in ("digest", "steps")}
        text = json.dumps(body, sort_keys=True, separators=(",", ":"))
    else:
        text = _canonical_json({k: v for k, v in data.items() if k != "digest"})
    return hashlib.sha256(text.encode()).hexdigest()


def _whole_digest(whole: dict) -> str:
    """The digest of a whole certificate (:meth:`Certificate.to_dict`): every field but
    ``digest``, the exact part with its own digest included, as canonical JSON."""
    text = _canonical_json({k: v for k, v in whole.items() if k != "digest"})
    return hashlib.sha256(text.encode()).hexdigest()


def _canonical(value):
    """``value`` with tuples as lists and every infinite or undefined float as ``None``."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _canonical(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_canonical(v) for v in value]
    return value


def _canonical_json(value) -> str:
    return json.dumps(_canonical(value), sort_keys=True, separators=(",", ":"), allow_nan=False)


class _Spectra:
    """Rigorous eigenvalue enclosures of a certificate's loop matrices, each found once.

    Parameters
    ----------
    loops : dict
        ``{name: k×k Gaussian-rational matrix}``.
    prec : int
        Working precision (bits) of the enclosures.
    """

    def __init__(self, loops: dict, prec: int):
        self.loops = loops
        self.prec = prec
        self._found: dict = {}
        self._figures: dict = {}

    def enclosures(self, name: str) -> tuple[list, bool]:
        """``(balls, isolated)`` of loop ``name`` (``_exact.eigen_enclosures``).

        Raises
        ------
        ValueError
            No finite enclosures (each time it is asked).
        """
        return self._counted(name)[:2]

    def _counted(self, name: str) -> tuple[list, bool, int]:
        from . import _exact

        if name not in self._found:
            try:
                found = _exact.eigen_enclosures_counted(self.loops[name], self.prec)
            except ValueError as err:
                found = err
            self._found[name] = found
        found = self._found[name]
        if isinstance(found, ValueError):
            raise ValueError(str(found))
        return found

    def rtol(self, name: str) -> float:
        """The relative difference a numeric figure of loop ``name`` may have from its
        rigorous value: ``NUMERIC_RTOL``, or 4·eps^(1/m) when an eigenvalue has
        multiplicity m (floating point gets it only to about eps^(1/m))."""
        try:
            _, _, most = self._counted(name)
        except ValueError:
            return NUMERIC_RTOL
        return NUMERIC_RTOL if most <= 1 else max(NUMERIC_RTOL, 4 * EPS ** (1 / most))

    def figures(self, name: str) -> dict | None:
        """The intervals of ``_exact.spectrum_figures`` for loop ``name`` (``None`` when
        there are no enclosures)."""
        from . import _exact

        if name not in self._figures:
            try:
                balls, _ = self.enclosures(name)
            except ValueError:
                self._figures[name] = None
            else:
                self._figures[name] = _exact.spectrum_figures(balls, self.prec)
        return self._figures[name]

    def delay_lower(self, name: str):
        """The exact lower bound of ``_exact.delay_lower_bound`` for loop ``name``
        (``None`` when it cannot be computed)."""
        from . import _exact

        try:
            lower, _ = _exact.delay_lower_bound(self.loops[name], self.prec, self.enclosures(name))
        except ValueError:
            return None
        return lower

    def max_period(self, name: str) -> float | None:
        """min 2 Re λ/|λ|² of loop ``name``: the float nearest the middle of its
        rigorous interval (its lower end when undecided, ``None`` without enclosures)."""
        fig = self.figures(name)
        if fig is None:
            return None
        lo, hi = fig["max_sample_period"]
        return lo if not math.isfinite(hi) else lo + (hi - lo) / 2


# ------------------------------------------------------- reading an untrusted certificate

#: Most agents a certificate may describe. lapform proves teams of up to
#: ``pipeline.EXACT_MAX`` = 60 agents exactly by default and larger ones on request; the
#: cap only keeps a forged n from sizing the work.
MAX_AGENTS = 2000

#: Most digits per follower of ξ and of the weights scaled to integers (by the least
#: common denominator of each), the numbers that grow with the team: lapform's own
#: certificates need at most 35 (full-precision float shapes, or ξ solved exactly from
#: the kernel of a bare Laplacian). The cap is over three times that, not ten: the
#: checks' time grows faster than the length of the integers, and this keeps a forged
#: certificate within about ten times what the slowest genuine one of its size costs.
MAX_DIGITS_PER_FOLLOWER = 120

#: Most digits of every other matrix the proof eliminates (the gains, H_ff, H_fl, the
#: Lyapunov matrices) scaled to integers, and of the margin bounds γ and the sample
#: period h that enter them: lapform's own certificates need at most 20 (the dyadic
#: Lyapunov matrices 13, the shortest decimal of a float period 18), so the cap is five
#: times that.
MAX_MATRIX_DIGITS = 100

#: The working precisions (bits) a certificate may ask the delay enclosures for:
#: lapform issues 128 (``DELAY_PRECISION``); at 1024 the enclosures of 58 followers
#: take 13 s a loop, at 4096 over a minute.
PRECISION_RANGE = (53, 1024)

#: Largest certificate text read (bytes of its JSON): lapform's own are far smaller
#: (7 kB for the six-robot paper system), and ``lapform recheck`` reads at most this
#: much of a file, so a device or a huge file cannot exhaust the memory.
MAX_CERTIFICATE_BYTES = 64 * 2**20

_LOOPS = ("formation", "velocity")
_BOUNDS = ("formation_bound", "velocity_bound")


@dataclass(frozen=True)
class _Body:
    """A certificate body, shape-checked and with every number read as an exact rational.

    Gaussian rationals are ``(re, im)`` pairs of ``fmpq``; ``p_*`` are ``None`` when the
    certificate holds no such Lyapunov matrix; ``sampled`` and ``delay`` are ``None``
    when it makes no such claim.
    """

    n: int
    leaders: tuple[int, int]
    followers: list[int]
    formation: list
    sources: np.ndarray
    targets: np.ndarray
    weights: list
    gains: list
    formation_bound: object
    velocity_bound: object
    p_formation: list | None
    p_velocity: list | None
    h_ff: list
    h_fl: list
    sampled: dict | None
    delay: dict | None
    robust: dict | None = None
    fmt: str = CERTIFICATE_FORMAT
    gain_digits: int = 6
    numeric_gains: list | None = None
    steps: tuple = ()


#: The fields of each object of a certificate, by format (``steps[]`` for each claim).
_FIELDS_V1 = {
    "": (
        "format",
        "n",
        "leaders",
        "steps",
        "formation",
        "edges",
        "weights",
        "gains",
        "gain_digits",
        "formation_bound",
        "velocity_bound",
        "P_formation",
        "P_velocity",
        "H_ff",
        "H_fl",
        "sampled",
        "delay",
        "robust",
        "digest",
    ),
    "steps[]": ("claim", "ok", "why"),
    "sampled": ("model", "period", "max_period", "P_formation", "P_velocity"),
    "sampled.max_period": _LOOPS,
    "delay": ("model", "precision", "tau", "formation_bound", "velocity_bound"),
    "robust": ("model", "relative_error", "bound", "t", "P", "scaling"),
}
_FIELDS = {**_FIELDS_V1, "": (*_FIELDS_V1[""], "numeric_gains")}
#: The fields of a whole certificate (:meth:`Certificate.to_dict`) around its exact part.
_WHOLE_FIELDS_V1 = {
    "": (
        "stable",
        "formation_margin",
        "velocity_margin",
        "poles",
        "offending",
        "lyapunov",
        "dcgain_error",
        "delay_margin",
        "max_sample_period",
        "limits",
        "decay_rate",
        "transient_bound",
        "exact",
        "exact_ok",
        "seconds",
    ),
    "limits": _LOOPS,
    "limits.formation": ("delay_margin", "max_sample_period", "damping", "max_modulus"),
    "limits.velocity": ("delay_margin", "max_sample_period", "damping", "max_modulus"),
    "lyapunov": ("min_eig_P", "max_eig_AtP_PA", "residual", "method"),
    "offending[]": ("eigenvalue", "block"),
    "seconds": ("numeric", "exact"),
}
_WHOLE_FIELDS = {**_WHOLE_FIELDS_V1, "": (*_WHOLE_FIELDS_V1[""], "digest")}


def _unknown_fields(data: dict, fields: dict, fmt: str, prefix: str = "") -> list[str]:
    """A problem for every field of ``data`` (and of its objects ``fields`` lists) that
    a certificate of format ``fmt`` does not have."""
    problems = []

    def visit(obj, key: str, where: str) -> None:
        if not isinstance(obj, dict) or key not in fields:
            return
        for name in obj:
            path = f"{where}.{name}" if where else str(name)
            if name not in fields[key]:
                problems.append(
                    f"{prefix}{path}: not a field of a {fmt} certificate, which holds "
                    f"{', '.join(fields[key])} there: a reader could take it for a proven "
                    f"statement; remove it or certify again"
                )
        for name, value in obj.items():
            sub = f"{key}.{name}" if key else str(name)
            path = f"{where}.{name}" if where else str(name)
            if isinstance(value, list) and f"{sub}[]" in fields:
                for i, item in enumerate(value):
                    visit(item, f"{sub}[]", f"{path}[{i}]")
            else:
                visit(value, sub, path)

    visit(data, "", "")
    return problems


def _where(path: tuple) -> str:
    """``('sampled', 'P_formation', 0, 1)`` → ``'sampled.P_formation[0][1]'``."""
    out = ""
    for key in path:
        out += f"[{key}]" if isinstance(key, int) else (f".{key}" if out else key)
    return out


def _describe(value) -> str:
    from . import _exact

    return _exact.describe(value)


def _bad(path: tuple, message: str) -> InputError:
    return InputError(f"certificate: {_where(path)}: {message}")


def _field(obj: dict, key: str, path: tuple = (), *, required: bool = True):
    """``obj[key]``; a missing required key is an InputError, a missing optional one ``None``."""
    if key not in obj:
        if required:
            raise _bad((*path, key), "missing")
        return None
    return obj[key]


def _object(value, path: tuple) -> dict:
    if not isinstance(value, dict):
        raise _bad(path, f"expected an object, got {_describe(value)}")
    return value


def _array(value, path: tuple, length: int | None = None, what: str = "") -> list:
    """A JSON array (list or tuple), of exactly ``length`` entries when given."""
    if not isinstance(value, list | tuple):
        raise _bad(path, f"expected an array, got {_describe(value)}")
    if length is not None and len(value) != length:
        raise _bad(path, f"has {len(value)} entries, expected {length} ({what})")
    return value


def _integer(value, path: tuple, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _bad(path, f"{_describe(value)} is not an integer")
    if not lo <= value <= hi:
        raise _bad(path, f"{_describe(value)} is outside {lo}..{hi}")
    return value


def _rational(value, path: tuple, digits: int | None = None):
    """An exact rational of at most ``digits`` digits a part (``_exact.MAX_DIGITS``)."""
    from . import _exact

    try:
        return _exact.parse(value, _exact.MAX_DIGITS if digits is None else digits)
    except ValueError as err:
        raise _bad(path, str(err)) from None


def _gaussian(value, path: tuple, digits: int | None = None) -> tuple:
    re, im = _array(value, path, 2, "a Gaussian rational [re, im]")
    return _rational(re, (*path, 0), digits), _rational(im, (*path, 1), digits)


def _vector(value, path: tuple, length: int, what: str, read=_gaussian, digits=None) -> list:
    entries = _array(value, path, length, what)
    return [read(v, (*path, i), digits) for i, v in enumerate(entries)]


def _matrix(value, path: tuple, rows: int, cols: int, what: str, read=_gaussian) -> list:
    """A ``rows``×``cols`` matrix; every row's length is checked before its entries are read."""
    shape = f"a {rows}×{cols} matrix: {what}"
    lines = _array(value, path, rows, shape)
    return [_vector(row, (*path, r), cols, shape, read) for r, row in enumerate(lines)]


def _optional(value, read, *args):
    return None if value is None else read(value, *args)


def _flat(nested) -> list:
    """The rationals of a read list or matrix (of Gaussian rationals or not), in order."""
    if isinstance(nested, list | tuple):
        return [q for item in nested for q in _flat(item)]
    return [nested]


def _cap_height(path: tuple, nested, digits: int, rule: str) -> None:
    """Refuse a list or matrix whose entries, scaled to integers, exceed ``digits`` digits.

    The exact eliminations scale each matrix by the least common denominator of its
    entries and work on the integers that gives; their cost grows with the length of
    those integers, which this bounds (the bound of every product the proof forms is
    the sum of its factors'). Each pass stops as soon as it passes the cap, so this
    costs O(entries) operations on integers of O(digits) digits at most.
    """
    from . import _exact

    bound = _exact.flint.fmpz(10) ** digits
    entries = _flat(nested)
    lcm = _exact.flint.fmpz(1)
    for q in entries:
        lcm = lcm.lcm(q.q)
        if lcm >= bound:
            break
    else:
        if all(abs(q.p) * (lcm // q.q) < bound for q in entries):
            return
    raise _bad(
        path,
        f"its entries, scaled to integers by their least common denominator, have more "
        f"than {digits} digits ({rule})",
    )


_MATRIX_RULE = (
    f"at most {MAX_MATRIX_DIGITS} for the gains, H and a Lyapunov matrix; lapform's own "
    f"certificates need at most 20"
)


_NUMERIC_RULE = (
    "at most 500 for the designed gains, which only the eigenvalue enclosures use; the "
    "shortest decimals of floats from 1e-150 to 1e150 need at most 360"
)


def _scalar(value, path: tuple):
    """A rational that enters the eliminations (γ, h), capped like a matrix's entries."""
    return _rational(value, path, MAX_MATRIX_DIGITS)


def _read_edges(value, n: int) -> np.ndarray:
    edges = _array(value, ("edges",))
    if len(edges) > n * (n - 1):
        raise _bad(
            ("edges",),
            f"has {len(edges)} entries, more than the {n * (n - 1)} distinct edges of {n} agents",
        )
    out = np.empty((len(edges), 2), dtype=np.int64)
    seen: dict[tuple[int, int], int] = {}
    for e, pair in enumerate(edges):
        path = ("edges", e)
        j, i = _array(pair, path, 2, "an edge [source, target]")
        j = _integer(j, (*path, 0), 0, n - 1)
        i = _integer(i, (*path, 1), 0, n - 1)
        if i == j:
            raise _bad(path, f"[{j}, {i}] is a self-loop")
        if (j, i) in seen:
            raise _bad(path, f"[{j}, {i}] repeats edges[{seen[j, i]}]")
        seen[j, i] = e
        out[e] = (j, i)
    return out


def _lyapunov(obj: dict, key: str, path: tuple, k: int) -> list | None:
    """An optional k×k Lyapunov matrix (``None`` when the certificate holds none)."""
    where = (*path, key)
    p = _optional(
        _field(obj, key, path, required=False),
        _matrix,
        where,
        k,
        k,
        "a row and a column per follower",
    )
    if p is not None:
        _cap_height(where, p, MAX_MATRIX_DIGITS, _MATRIX_RULE)
    return p


def _period_limit(value, path: tuple) -> float:
    """A recorded largest safe sample period: a finite number ≥ 0 (quoted in messages)."""
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    try:
        ok = ok and math.isfinite(value) and value >= 0
    except OverflowError:  # an integer beyond the float range
        ok = False
    if not ok:
        raise _bad(path, f"{_describe(value)} is not a finite number ≥ 0")
    return float(value)


def _read_sampled(value, k: int) -> dict:
    path = ("sampled",)
    sampled = _object(value, path)
    out: dict = {"period": _scalar(_field(sampled, "period", path), (*path, "period"))}
    limits = _field(sampled, "max_period", path, required=False)
    out["max_period"] = {}
    if limits is not None:
        limits = _object(limits, (*path, "max_period"))
        for name in _LOOPS:
            v = limits.get(name)
            out["max_period"][name] = _optional(v, _period_limit, (*path, "max_period", name))
    for name in _LOOPS:
        out[f"P_{name}"] = _lyapunov(sampled, f"P_{name}", path, k)
    return out


def _read_delay(value) -> dict:
    path = ("delay",)
    delay = _object(value, path)
    lo, hi = PRECISION_RANGE
    out: dict = {
        "precision": _integer(_field(delay, "precision", path), (*path, "precision"), lo, hi)
    }
    for key in ("tau", "formation_bound", "velocity_bound"):
        out[key] = _optional(_field(delay, key, path, required=False), _rational, (*path, key))
    return out


def _read_robust(value, k: int) -> dict:
    path = ("robust",)
    robust = _object(value, path)
    out: dict = {
        "relative_error": _scalar(_field(robust, "relative_error", path), (*path, "relative_error"))
    }
    for key in ("bound", "t"):
        out[key] = _optional(_field(robust, key, path, required=False), _scalar, (*path, key))
    out["P"] = _lyapunov(robust, "P", path, k)
    where = (*path, "scaling")
    out["scaling"] = _optional(
        _field(robust, "scaling", path, required=False),
        _vector,
        where,
        k,
        "a positive rational per follower",
        _rational,
    )
    if out["scaling"] is not None:
        _cap_height(where, out["scaling"], MAX_MATRIX_DIGITS, _MATRIX_RULE)
    return out


def _read_steps(value) -> tuple:
    """The stored claims: an array of ``{"claim": str, "ok": bool, "why": str}``."""
    out = []
    for i, st in enumerate(_array(value, ("steps",))):
        path = ("steps", i)
        st = _object(st, path)
        claim, ok, why = (_field(st, key, path) for key in ("claim", "ok", "why"))
        for key, v, kind in (("claim", claim, str), ("ok", ok, bool), ("why", why, str)):
            if not isinstance(v, kind):
                what = "true or false" if kind is bool else "a string"
                raise _bad((*path, key), f"{_describe(v)} is not {what}")
        out.append({"claim": claim, "ok": ok, "why": why})
    return tuple(out)


def _read_body(data: dict) -> _Body:
    """Check a certificate body's types, shapes and number sizes; read its numbers exactly.

    Every length is checked before the entries it counts are read, and every number's
    digits before an integer is built from it, so a forged body costs O(its size) here
    and is refused before any exact arithmetic. The caps on number sizes follow how
    lapform builds each field: ξ (solved exactly from the kernel when no shape is given)
    and the weights (the least-norm formula) grow with the team, everything else is
    shortest decimals or dyadic rounding.

    Raises
    ------
    InputError
        Naming the first offending field, e.g. ``certificate: gains[3][0]: ...``.
    """
    from . import _exact

    n = _integer(_field(data, "n"), ("n",), 3, MAX_AGENTS)
    k = n - 2
    per_team = max(_exact.MAX_DIGITS, MAX_DIGITS_PER_FOLLOWER * k)
    rule = (
        f"at most {per_team} for {k} followers; lapform's own certificates need at most "
        f"35 a follower"
    )
    raw = _array(_field(data, "leaders"), ("leaders",), 2, "the two leaders")
    leaders = tuple(_integer(v, ("leaders", i), 0, n - 1) for i, v in enumerate(raw))
    if leaders[0] == leaders[1]:
        raise _bad(("leaders",), f"names agent {leaders[0]} twice: the two leaders must differ")
    formation = _vector(
        _field(data, "formation"), ("formation",), n, "one point per agent", digits=per_team
    )
    _cap_height(("formation",), formation, per_team, rule)
    edges = _read_edges(_field(data, "edges"), n)
    weights = _vector(_field(data, "weights"), ("weights",), len(edges), "one per edge")
    _cap_height(("weights",), weights, per_team, rule)
    gains = _vector(_field(data, "gains"), ("gains",), n, "one per agent")
    gain_digits = _integer(_field(data, "gain_digits"), ("gain_digits",), 0, MAX_GAIN_DIGITS)
    fmt = data.get("format", CERTIFICATE_FORMAT)
    numeric_gains = None
    if fmt == CERTIFICATE_FORMAT:
        numeric_gains = _vector(
            _field(data, "numeric_gains"), ("numeric_gains",), n, "one per agent"
        )
        _cap_height(("numeric_gains",), numeric_gains, _exact.MAX_DIGITS, _NUMERIC_RULE)
    bounds = {key: _scalar(_field(data, key), (key,)) for key in _BOUNDS}
    p_formation = _lyapunov(data, "P_formation", (), k)
    p_velocity = _lyapunov(data, "P_velocity", (), k)
    h_ff = _matrix(
        _field(data, "H_ff"), ("H_ff",), k, k, "a row and a column per follower", _rational
    )
    h_fl = _matrix(
        _field(data, "H_fl"), ("H_fl",), k, 2, "a row per follower, a column per leader", _rational
    )
    for key, entries in (("gains", gains), ("H_ff", h_ff), ("H_fl", h_fl)):
        _cap_height((key,), entries, MAX_MATRIX_DIGITS, _MATRIX_RULE)
    sampled = _field(data, "sampled", required=False)
    delay = _field(data, "delay", required=False)
    robust = _field(data, "robust", required=False)
    steps = _read_steps(_field(data, "steps"))
    return _Body(
        n=n,
        leaders=leaders,
        followers=[v for v in range(n) if v not in leaders],
        formation=formation,
        sources=edges[:, 0],
        targets=edges[:, 1],
        weights=weights,
        gains=gains,
        formation_bound=bounds["formation_bound"],
        velocity_bound=bounds["velocity_bound"],
        p_formation=p_formation,
        p_velocity=p_velocity,
        h_ff=h_ff,
        h_fl=h_fl,
        sampled=None if sampled is None else _read_sampled(sampled, k),
        delay=None if delay is None else _read_delay(delay),
        robust=None if robust is None else _read_robust(robust, k),
        fmt=fmt,
        gain_digits=gain_digits,
        numeric_gains=numeric_gains,
        steps=steps,
    )


# ------------------------------------------------------------------------- the claims


def _check_claims(data: dict) -> dict:
    """Verify every exact claim of a certificate body from its own data.

    Raises
    ------
    InputError
        A malformed body (see :func:`_read_body`).
    """
    return {"steps": _claims(_read_body(data))}


def _claims(body: _Body) -> list[dict]:
    """The proof steps of a read certificate body, each ``{"claim", "ok", "why"}``."""
    return _prove(body)[0]


def _prove(body: _Body) -> tuple[list[dict], _Spectra | None]:
    """The proof steps of a read certificate body and the enclosures of its loops
    (``None`` when the proof stops before the loops are built)."""
    from . import _exact

    steps: list[dict] = []

    def step(claim, ok, why=""):
        steps.append({"claim": claim, "ok": bool(ok), "why": "" if ok else why})
        return ok

    n, lead, xi, w = body.n, body.leaders, body.formation, body.weights
    src, dst = body.sources, body.targets
    into = np.flatnonzero(np.isin(dst, lead))
    if into.size:
        e = int(into[0])
        step(
            "leader rows of L are zero",
            False,
            f"edges[{e}] = [{src[e]}, {dst[e]}] points into leader {dst[e]}: leaders hear nobody",
        )
        return steps, None
    one = (_exact.flint.fmpq(1), _exact.ZERO)
    r1 = _exact.row_residuals(n, src, dst, w, [one] * n)
    bad1 = [i for i, (a, b) in enumerate(r1) if a != 0 or b != 0]
    step(
        "L·1 = 0 (every follower's diagonal is the exact sum of its weights)",
        not bad1,
        f"row {bad1[0]} of L does not sum to zero" if bad1 else "",
    )
    rx = _exact.row_residuals(n, src, dst, w, xi)
    bad = [i for i, (a, b) in enumerate(rx) if a != 0 or b != 0]
    step("L·ξ = 0 exactly", not bad, f"(L·ξ)_{bad[0]} ≠ 0" if bad else "")
    distinct = xi[lead[0]] != xi[lead[1]]
    block, m, hff = _loops(body)
    det = block.det()
    step(
        "rank L = n − 2 (det of L_ff's real embedding ≠ 0, ξ_r1 ≠ ξ_r2)",
        det != 0 and distinct,
        "L_ff is singular" if det == 0 else "the leaders share a shape point",
    )
    d = body.gains
    off = [r for r in lead if d[r] != one]
    step(
        "leaders' gains are 1",
        not off,
        f"leader {off[0]}'s gain is {_exact.to_str(d[off[0]])}, not 1" if off else "",
    )
    _definite_claim(
        step,
        m,
        body.p_formation,
        body.formation_bound,
        "formation: Re λ(D_f L_ff) > {γ}: P ≻ 0 and (M − γI)ᴴP + P(M − γI) ≻ 0, M = D_f L_ff",
    )
    k = len(body.followers)
    hfl = body.h_fl
    bad_rows = [
        r
        for r in range(k)
        if sum((hff[r][c][0] for c in range(k)), _exact.ZERO) + sum(hfl[r], _exact.ZERO) != 0
    ]
    step(
        "H·1 = 0 on the follower rows",
        not bad_rows,
        f"row {bad_rows[0]} of [H_ff H_fl] does not sum to zero" if bad_rows else "",
    )
    _definite_claim(
        step,
        hff,
        body.p_velocity,
        body.velocity_bound,
        "velocity: Re λ(H_ff) > {γ}: P ≻ 0 and (H_ff − γI)ᵀP + P(H_ff − γI) ≻ 0",
    )
    loops = {"formation": ("D_f L_ff", m), "velocity": ("H_ff", hff)}
    prec = DELAY_PRECISION if body.delay is None else body.delay["precision"]
    spectra = _Spectra({"formation": m, "velocity": hff}, prec)
    if body.sampled is not None:
        _sampled_claims(step, body.sampled, loops)
    if body.delay is not None:
        _delay_claims(step, body.delay, loops, spectra)
    if body.robust is not None:
        _robust_claim(step, body.robust, m)
    return steps, spectra


def _exact_loops(data: dict) -> tuple:
    """The exact loop matrices of a certificate body (a dict; see :func:`_loops`)."""
    return _loops(_read_body(data))


def _loops(body: _Body) -> tuple:
    """The exact loop matrices of a read certificate body.

    Returns
    -------
    block : fmpq_mat
        The real embedding of L_ff.
    m : list of list of (fmpq, fmpq)
        M = D_f L_ff (row r of L_ff scaled by the follower's gain d_r).
    hff : list of list of (fmpq, fmpq)
        H_ff.
    """
    from . import _exact

    f = body.followers
    block = _exact.follower_block(body.n, f, body.sources, body.targets, body.weights)
    lff = _exact.unembed(block)
    d = body.gains
    k = len(f)
    m = [[_mul(d[f[r]], lff[r][c]) for c in range(k)] for r in range(k)]
    hff = [[(v, _exact.ZERO) for v in row] for row in body.h_ff]
    return block, m, hff


def _sampled_claims(step, sampled: dict, loops: dict) -> None:
    """ρ(I − hM) < 1 for each loop: P ≻ 0 and P − AᴴPA ≻ 0 on the real embeddings."""
    from . import _exact

    h = sampled["period"]
    for name, (label, mat) in loops.items():
        claim = (
            f"sampled {name} loop at h = {h} s (zero-order hold / forward Euler) is stable: "
            f"P ≻ 0 and P − AᴴPA ≻ 0, A = I − h·{label}"
        )
        hmax = sampled["max_period"].get(name)
        if hmax is None:
            limit = "the certificate does not record the largest safe sample period"
        else:
            limit = (
                f"the largest safe sample period of the {name} loop is {hmax:.4g} s "
                f"(min 2 Re λ/|λ|²)"
            )
        if not h > 0:
            step(claim, False, f"the sample period h = {h} s must be positive")
            continue
        p = sampled[f"P_{name}"]
        if p is None:
            step(
                claim,
                False,
                f"h = {_float(h):.4g} s is at or beyond the limit: {limit}; sample faster, "
                f"h < {hmax:.4g} s"
                if hmax is not None
                else f"no Lyapunov matrix: {limit}",
            )
            continue
        if hmax is not None and _float(h) >= hmax:
            near = f"h = {_float(h):.4g} s is at or beyond the limit: {limit}"
        elif hmax is not None:
            near = (
                f"h is {_float(h) / hmax:.1%} of the largest safe sample period of the "
                f"{name} loop ({hmax:.4g} s), so close that the Lyapunov matrix is too "
                f"ill-conditioned to round to a proof: take a slightly smaller h"
            )
        else:
            near = limit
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
        emb_p = _definite_p(step, claim, p, f"; {near}")
        if emb_p is None:
            continue
        ok_q, idx_q = _exact.positive_definite(emb_p - emb_a.transpose() * emb_p * emb_a)
        step(claim, ok_q, f"P − AᴴPA is not positive definite ({_pivot(idx_q)}); {near}")


def _delay_claims(step, delay: dict, loops: dict, spectra: _Spectra) -> None:
    """τ_lo ≤ min (π/2 − |arg λ|)/|λ| from rigorous enclosures, and τ < τ_lo if given."""
    from . import _exact

    prec = delay["precision"]
    tau = delay["tau"]
    for name, (label, mat) in loops.items():
        bound = delay[f"{name}_bound"]
        shown = "none" if bound is None else f"{bound} s (≈ {_float(bound):.4g} s)"
        claim = f"uniform delay τ < τ_lo = {shown} keeps the {name} loop stable"
        given = "" if tau is None else f"; the given τ = {tau} s is below it"
        if bound is not None and not bound > 0:
            step(claim + given, False, f"the delay bound τ_lo = {bound} s must be positive")
            continue
        if tau is not None and not tau > 0:
            step(claim + given, False, f"the given delay τ = {tau} s must be positive")
            continue
        try:
            lower, isolated = _exact.delay_lower_bound(mat, prec, spectra.enclosures(name))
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
        elif bound is None or not bound <= lower:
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
    """``q`` as a float for a message (±inf beyond the float range)."""
    try:
        return float(Fraction(int(q.p), int(q.q)))
    except OverflowError:
        return math.inf if q > 0 else -math.inf


def _mul(a, b):
    return (a[0] * b[0] - a[1] * b[1], a[0] * b[1] + a[1] * b[0])


def _pivot(index: int | None) -> str:
    return "it is not symmetric" if index is None else f"pivot {index} of its real embedding"


def _definite_p(step, claim: str, p, why: str = ""):
    """The real embedding of P when P ≻ 0; else the claim's failed step (``why``
    appended to its reason) and None."""
    from . import _exact

    emb_p = _exact.embed(p)
    ok_p, idx_p = _exact.positive_definite(emb_p)
    if not ok_p:
        step(claim, False, f"P is not positive definite ({_pivot(idx_p)})" + why)
        return None
    return emb_p


def _definite_claim(step, m, p, gamma, template: str) -> None:
    """Re λ(m) > γ: P ≻ 0 and (m − γI)ᴴP + P(m − γI) ≻ 0 on the real embeddings."""
    from . import _exact

    claim = template.format(γ=gamma)
    if p is None:
        step(claim, False, "no Lyapunov matrix: the numeric margin is not positive")
        return
    if not gamma > 0:
        step(claim, False, f"the claimed margin bound γ = {gamma} must be positive")
        return
    k = len(m)
    shifted = [
        [(m[r][c][0] - (gamma if r == c else 0), m[r][c][1]) for c in range(k)] for r in range(k)
    ]
    emb_m = _exact.embed(shifted)
    emb_p = _definite_p(step, claim, p)
    if emb_p is None:
        return
    q = emb_m.transpose() * emb_p + emb_p * emb_m
    ok_q, idx_q = _exact.positive_definite(q)
    step(claim, ok_q, f"(M − γI)ᴴP + P(M − γI) is not positive definite ({_pivot(idx_q)})")


def _robust_claim(step, robust: dict, m) -> None:
    """Re λ((I + Δ)M) > γ for every complex diagonal |δ_i| <= ε.

    With P ≻ 0 and t > 0, Young's inequality gives PΔM + MᴴΔᴴP ≽ −tP² − MᴴΔᴴΔM/t ≽
    −tP² − (ε²/t)MᴴM, so N = MᴴP + PM − 2γP − tP² − (ε²/t)MᴴM ≻ 0 makes
    ((I+Δ)M)ᴴP + P(I+Δ)M − 2γP ≻ 0 for every such Δ: every eigenvalue of (I + Δ)M has
    real part above γ. With a positive diagonal scaling S in the certificate the same is
    proven for M̂ = S⁻¹MS: S commutes with Δ, so (I + Δ)M̂ = S⁻¹(I + Δ)MS has the
    eigenvalues of (I + Δ)M. Checked on the real embeddings, in rationals.
    """
    from . import _exact

    eps, gamma, t, p = robust["relative_error"], robust["bound"], robust["t"], robust["P"]
    scaling = robust.get("scaling")
    on = "M" if scaling is None else "M̂ = S⁻¹MS (S the certificate's diagonal scaling)"
    claim = (
        f"robust formation: Re λ((I + Δ)D_f L_ff) > {gamma} for every complex diagonal Δ "
        f"with |δ_i| <= {eps}: P ≻ 0 and MᴴP + PM − 2γP − tP² − (ε²/t)MᴴM ≻ 0 on {on} "
        f"(t = {t})"
    )
    if not (0 <= eps < 1):
        step(claim, False, f"the relative error ε = {eps} must lie in [0, 1)")
        return
    if p is None or gamma is None or t is None:
        step(claim, False, "no Lyapunov matrix: the numeric robust bound is not positive")
        return
    if not gamma > 0:
        step(claim, False, f"the claimed margin bound γ = {gamma} must be positive")
        return
    if not t > 0:
        step(claim, False, f"the Young parameter t = {t} must be positive")
        return
    emb_m = _exact.embed(m)
    if scaling is not None:
        if not all(v > 0 for v in scaling):
            step(claim, False, "every entry of the diagonal scaling S must be positive")
            return
        # S⁻¹MS has the spectrum of M, and (I + Δ)S⁻¹MS = S⁻¹(I + Δ)MS (S, Δ diagonal)
        k = len(scaling)
        s_emb = _exact.flint.fmpq_mat(2 * k, 2 * k)
        s_inv = _exact.flint.fmpq_mat(2 * k, 2 * k)
        for i, v in enumerate(scaling):
            for j in (i, k + i):
                s_emb[j, j] = v
                s_inv[j, j] = 1 / v
        emb_m = s_inv * emb_m * s_emb
    emb_p = _definite_p(step, claim, p)
    if emb_p is None:
        return
    mt = emb_m.transpose()
    big = mt * emb_p + emb_p * emb_m - 2 * gamma * emb_p - t * (emb_p * emb_p)
    big -= (eps * eps / t) * (mt * emb_m)
    ok_n, idx_n = _exact.positive_definite(big)
    step(
        claim,
        ok_n,
        f"MᴴP + PM − 2γP − tP² − (ε²/t)MᴴM is not positive definite ({_pivot(idx_n)})",
    )


# ------------------------------------------------------------------------------ recheck


@dataclass(frozen=True)
class RecheckResult:
    """The outcome of :func:`recheck`. ``bool(result)`` is ``result.ok``.

    Attributes
    ----------
    ok : bool
        The digests match, every claim was proven again and every stored claim and
        number agrees with what was re-proven.
    problems : tuple of str
        Why not, one non-empty reason per failed check (empty when ok).
    proven : tuple of str
        The claims proven again (as recheck states them, not as stored).
    format : str
        The certificate's format, e.g. ``'lapform-certificate/2'``.
    notes : tuple of str
        What the reader should know besides: for an old format, what it leaves out.
    agreed : tuple of str
        The stored fields compared with what was re-proven and found to agree.
    """

    ok: bool
    problems: tuple[str, ...]
    proven: tuple[str, ...]
    format: str = CERTIFICATE_FORMAT
    notes: tuple[str, ...] = ()
    agreed: tuple[str, ...] = ()

    def __bool__(self) -> bool:
        return self.ok

    @property
    def old_format(self) -> bool:
        """Whether the certificate is of an older format than :func:`certify` issues."""
        return self.format != CERTIFICATE_FORMAT

    def summary(self) -> str:
        """One line per claim proven and per problem, and the notes."""
        head = "recheck: every claim PROVEN again" if self.ok else "recheck: FAILED"
        if self.old_format:
            head += f" (old format {self.format})"
        lines = [head] + [f"  [proven] {c}" for c in self.proven]
        if self.agreed:
            lines.append(f"  [agrees] stored and re-proven: {', '.join(self.agreed)}")
        lines += [f"  [note] {n}" for n in self.notes]
        return "\n".join(lines + [f"  [FAILED] {p}" for p in self.problems])

    def to_dict(self) -> dict:
        """JSON-safe form."""
        return {
            "ok": self.ok,
            "problems": list(self.problems),
            "proven": list(self.proven),
            "format": self.format,
            "notes": list(self.notes),
            "agreed": list(self.agreed),
        }


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number a certificate may hold")


def _load(certificate) -> tuple[dict | None, dict]:
    """``(whole, exact)``: the whole certificate (``None`` when only the exact part was
    given) and the exact part, of any accepted form, or an InputError saying why not."""
    if isinstance(certificate, Certificate):
        if certificate.exact is None:
            raise InputError("certificate: it has no exact part: certify with exact=True")
        certificate = certificate.to_dict()
    if isinstance(certificate, str | bytes | bytearray):
        if len(certificate) > MAX_CERTIFICATE_BYTES:
            unit = "characters" if isinstance(certificate, str) else "bytes"
            raise InputError(
                f"certificate: {len(certificate)} {unit} of JSON, more than the "
                f"{MAX_CERTIFICATE_BYTES // 2**20} MiB a certificate may hold "
                f"(MAX_CERTIFICATE_BYTES); lapform's own are far smaller"
            )
        try:
            from ._validation import unique_keys

            certificate = json.loads(
                certificate, parse_constant=_no_constant, object_pairs_hook=unique_keys
            )
        except json.JSONDecodeError as err:
            raise InputError(
                f"certificate: not valid JSON: line {err.lineno} col {err.colno}: {err.msg}"
            ) from None
        except RecursionError:
            raise InputError("certificate: not valid JSON: nested too deeply") from None
        except InputError as err:  # a repeated key
            raise InputError(
                f"certificate: {err}; a certificate holds each key once, so this one was "
                "altered: certify again"
            ) from None
        except ValueError as err:  # NaN / Infinity, an integer beyond Python's digit limit
            raise InputError(f"certificate: not valid JSON: {err}") from None
    whole = None
    if isinstance(certificate, dict) and "exact" in certificate and "format" not in certificate:
        if certificate["exact"] is None:
            raise InputError("certificate: it has no exact part: certify with exact=True")
        whole, certificate = certificate, certificate["exact"]
    if not isinstance(certificate, dict):
        where = "exact: " if whole is not None else ""
        raise InputError(
            f"certificate: {where}expected a {CERTIFICATE_FORMAT} certificate (a dict, its "
            f"JSON text or a Certificate), got {_describe(certificate)}"
        )
    if certificate.get("format") not in _FORMATS:
        raise InputError(
            f"certificate: format: {_describe(certificate.get('format'))}: not a "
            f"{CERTIFICATE_FORMAT} certificate (nor of the older "
            f"{', '.join(OLD_CERTIFICATE_FORMATS)})"
        )
    return whole, certificate


def _old_format_note(fmt: str, whole: bool) -> str:
    return (
        f"old format {fmt}: its digest leaves out the claims (steps), it has no digest of "
        f"the figures around its exact part, and it holds no designed gains"
        + (
            ", so the numeric figures were compared with the deployed gains (rounded to "
            "gain_digits decimals)"
            if whole
            else ""
        )
        + "; recheck compared every stored claim and number with what it proves now. "
        f"Certify again for a {CERTIFICATE_FORMAT} certificate, whose digests cover them"
    )


def recheck(certificate) -> RecheckResult:
    """Re-verify an exact certificate from its JSON alone.

    The certificate is untrusted input: malformed or oversized data is refused before
    any exact arithmetic, with an :class:`~lapform.exceptions.InputError` naming the
    field; well-formed data whose claims are false, or whose stored claims and numbers
    differ from what is re-proven, gives ``ok=False`` with the reasons.

    Parameters
    ----------
    certificate : dict or str or bytes or Certificate
        The ``exact`` part of a :class:`Certificate`, or the whole certificate (a
        Certificate, its ``to_dict()``, or the JSON text of either, as
        ``lapform certify --exact -o FILE`` writes it), whose numeric figures are then
        checked too.

    Returns
    -------
    RecheckResult
        ``ok`` when the digests match, every claim is proven again from the data and
        every stored claim and number agrees with what is re-proven; otherwise
        ``problems`` holds a non-empty reason for each failure (a digest mismatch, a
        false claim, a bound that is not positive, a stored claim or number that differs
        from the re-proven one, naming the field, the stored and the re-proven value,
        or a field the format does not have). An old-format certificate is rechecked
        too; ``format`` and ``notes`` say so.

    Raises
    ------
    InputError
        Malformed or hostile input, with a reason naming the field
        (``certificate: gains[3][0]: '1e999999' is not a rational p/q ...``): text that
        is not JSON (``certificate: not valid JSON: line L col C: ...``), longer than
        ``MAX_CERTIFICATE_BYTES`` (64 MiB) or holding a key twice in one object (named
        in the message), a wrong format, a missing key, a wrong type, a list of the
        wrong length or a matrix of the wrong shape, leaders out of range or repeated,
        an edge out of range, a self-loop or a repeated edge, a delay precision outside
        53..1024 bits, or a number beyond the caps below.

    Notes
    -----
    What is compared, beyond proving every claim again (``lapform-certificate/2``):

    * the digest of the exact part covers every field, the claims (``steps``) included;
      that of the whole certificate every field around it. A digest shows only a
      naive edit (anyone can compute one), so every stored claim and number is also
      compared with what recheck re-proves:
    * ``steps``: every claim text, verdict and reason must be the one re-proven, in
      order;
    * ``gain_digits``: every deployed gain must be a multiple of 10^−gain_digits, and
      ``numeric_gains`` must round to the deployed gains as :func:`certify` rounds;
    * ``sampled.max_period``: within ``EXACT_RTOL`` = 1e-9 (relative) of min
      2 Re λ/|λ|² over the rigorous enclosures of the exact loop;
      ``delay.formation_bound`` / ``velocity_bound``: at most the rigorous lower bound
      and at least (1 − ``BOUND_RTOL``) times it (four significant digits);
      ``sampled.model``, ``delay.model``, ``robust.model``: the models proven;
    * the whole certificate's figures, of the designed gains (``numeric_gains``) and
      H_ff: ``formation_margin``, ``velocity_margin``, ``decay_rate``,
      ``delay_margin``, ``max_sample_period`` and the four ``limits`` of each loop
      within ``NUMERIC_RTOL`` = 1e-3 of their rigorous intervals, ``poles`` each near
      a pole −λ of the enclosures and every such pole near one, ``offending``,
      ``stable`` and ``exact_ok`` as re-proven, ``transient_bound`` (K, α) with K ≥ 1
      and α at most the decay rate, ``lyapunov.method`` one lapform uses. The numeric
      Lyapunov figures, ``dcgain_error`` and ``seconds`` are python-control's
      floating-point by-products: the digest covers them, recheck does not recompute
      them.

    The old format ``lapform-certificate/1`` is compared the same way, but its digest
    leaves out ``steps``, it has no whole-certificate digest and no ``numeric_gains``
    (its figures are compared with the deployed gains), and its ``sampled.max_period``
    are numpy floats (compared to ``NUMERIC_RTOL``).

    The caps, all checked while reading, before any exact arithmetic (the figures
    lapform's own certificates need are measured on the built-in scenarios and random
    teams up to n = 60, see ``tests/test_certify.py``):

    * n ≤ ``MAX_AGENTS`` = 2000, exactly two distinct leaders, at most n(n − 1)
      distinct edges, and every list and matrix of exactly its length or k×k shape
      (k = n − 2 followers);
    * every number a string ``[+-]digits[/digits]``: no decimal point or exponent
      (``'1e999999'`` alone would cost minutes to expand), at most
      ``_exact.MAX_DIGITS`` = 500 digits in its numerator and in its denominator
      (lapform's need at most 40);
    * the numbers the eliminations work on, scaled to integers by the least common
      denominator of their list or matrix: ξ and the weights at most
      ``MAX_DIGITS_PER_FOLLOWER`` = 120 digits per follower (at least 500; lapform's
      need at most 35), the gains, H, the Lyapunov matrices, γ and h at most
      ``MAX_MATRIX_DIGITS`` = 100 digits (lapform's need at most 20), and the designed
      gains ``numeric_gains``, which only the enclosures use, at most 500 (the shortest
      decimals of their floats: lapform's need at most 35).

    Reading costs O(size of the input), and breaking any cap is refused in well under
    0.5 s (under 1 ms for a 10⁶-digit number, an exponent or n = 2000 with six
    agents' data; 0.1 s for n = 2000 with 2000 points read first). Within the caps
    every matrix the checks eliminate, of order 2k, holds integers of
    B = O(k·MAX_DIGITS_PER_FOLLOWER + MAX_MATRIX_DIGITS) digits, so the fraction-free
    eliminations, which dominate, cost O(k³) multiplications of integers of O(k·B)
    digits; the eigenvalue enclosures O(k³) ball operations at the stated precision
    (one more for the designed gains of a whole certificate when they differ from the
    deployed ones). On one core, lapform's own certificates (sampled and delayed loops
    included) recheck in 0.01 s for the paper scenarios; with full-precision float
    shapes, the slowest kind, in about 0.5 s at n = 12, 13 s at n = 20 and 9 minutes at
    n = 40; at n = 60 in 1.5 to 3 minutes for integer and 6 for two-decimal shapes. A
    forged certificate at the caps costs about ten times the slowest genuine one of its
    size (5 s against 0.5 s at n = 12, 125 s against 13 s at n = 20).

    Examples
    --------
    >>> import lapform
    >>> cert = lapform.certify(lapform.design("paper-six"), exact=True)
    >>> lapform.recheck(cert).ok
    True
    >>> lapform.recheck('{"n": 6, ')
    Traceback (most recent call last):
    ...
    lapform.exceptions.InputError: certificate: not valid JSON: line 1 col 10: Expecting ...
    """
    whole, data = _load(certificate)
    body = _read_body(data)
    fmt = body.fmt
    current = fmt == CERTIFICATE_FORMAT
    figures = None if whole is None else _read_whole(whole, len(body.followers))
    problems = []
    try:
        digest = _digest(data)
        whole_digest = _whole_digest(whole) if whole is not None and current else None
    except (TypeError, ValueError, RecursionError) as err:
        raise InputError(f"certificate: cannot be serialised as JSON: {err}") from None
    if data.get("digest") != digest:
        problems.append("digest mismatch: the certificate was altered after it was issued")
    if whole_digest is not None and whole.get("digest") != whole_digest:
        problems.append(
            "digest mismatch (whole certificate): the figures around the exact part, or the "
            "exact part, were altered after it was issued"
        )
    steps, spectra = _prove(body)
    problems += [f"{s['claim']}: {s['why']}" for s in steps if not s["ok"]]
    agreed: list[str] = []
    problems += _compare_steps(body.steps, steps, agreed)
    problems += _compare_numbers(data, body, spectra, agreed)
    if figures is not None:
        problems += _compare_whole(figures, body, spectra, steps, agreed)
    problems += _unknown_fields(data, _FIELDS if current else _FIELDS_V1, fmt)
    if whole is not None:
        fields = _WHOLE_FIELDS if current else _WHOLE_FIELDS_V1
        problems += _unknown_fields(whole, fields, fmt, prefix="(whole certificate) ")
    notes = () if current else (_old_format_note(fmt, whole is not None),)
    proven = tuple(s["claim"] for s in steps if s["ok"])
    return RecheckResult(
        not problems and bool(steps), tuple(problems), proven, fmt, notes, tuple(agreed)
    )


# ------------------------------------------------ comparing stored and re-proven values


def _quote(value) -> str:
    """A stored value for a message: a string quoted (shortened), a bool as JSON."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        from . import _exact

        return _exact.describe(value, limit=160)
    return str(value)


def _compare_steps(stored: tuple, proven: list[dict], agreed: list[str]) -> list[str]:
    """A problem for every stored claim, verdict or reason that is not the re-proven one."""
    problems = []
    for i, (mine, theirs) in enumerate(zip(stored, proven, strict=False)):
        for key in ("claim", "ok", "why"):
            if mine[key] != theirs[key]:
                problems.append(
                    f"steps[{i}].{key}: stored {_quote(mine[key])}, recheck proves "
                    f"{_quote(theirs[key])}: a stored claim must be the one proven; certify "
                    f"again"
                )
    if len(stored) > len(proven):
        problems.append(
            f"steps: stored {len(stored)} claims, recheck proves {len(proven)}: "
            f"steps[{len(proven)}] ({_quote(stored[len(proven)]['claim'])}) is not proven by "
            f"the data; certify again"
        )
    elif len(stored) < len(proven):
        problems.append(
            f"steps: stored {len(stored)} claims, recheck proves {len(proven)}: "
            f"{_quote(proven[len(stored)]['claim'])} is missing; certify again"
        )
    if not problems:
        agreed.append(f"steps ({len(proven)} claims)")
    return problems


def _interval_text(interval: tuple) -> str:
    lo, hi = interval
    return f"{lo:.10g}" if lo == hi else f"in [{lo:.10g}, {hi:.10g}]"


def _within(value: float, interval: tuple, rtol: float, atol: float = 0.0) -> bool:
    """Whether ``value`` lies in ``interval`` widened by ``rtol`` (relative) and ``atol``."""
    lo, hi = interval
    if math.isnan(value):
        return False
    low = lo - rtol * abs(lo) - atol if math.isfinite(lo) else lo
    high = hi + rtol * abs(hi) + atol if math.isfinite(hi) else hi
    return low <= value <= high


def _compare_numbers(data: dict, body: _Body, spectra, agreed: list[str]) -> list[str]:
    """A problem for every stored number of the exact part that differs from the
    re-proven one beyond its documented rounding (see :func:`recheck`)."""
    from . import _exact

    problems = []
    scale = 10**body.gain_digits
    off = [
        i
        for i, q in enumerate(body.gains)
        if any((part * scale).q != 1 for part in q)  # not a multiple of 10^-gain_digits
    ]
    if off:
        i = off[0]
        problems.append(
            f"gain_digits: stored {body.gain_digits}, but gains[{i}] = "
            f"{_exact.to_str(body.gains[i])} is not a multiple of 10^-{body.gain_digits}: "
            f"the deployed gains are not rounded to the decimals the certificate states"
        )
    else:
        agreed.append("gain_digits")
    if body.numeric_gains is not None:
        for f in range(len(body.gains)):  # the leaders' too: every stored figure is checked
            try:
                z = _exact.to_complex(body.numeric_gains[f])
                rounded = tuple(
                    _exact.flint.fmpq(round(part * scale), scale) for part in (z.real, z.imag)
                )
            except OverflowError:
                problems.append(
                    f"numeric_gains[{f}]: stored {_quote(_exact.to_str(body.numeric_gains[f]))}, "
                    f"beyond the float range: no designed gain is a float that large"
                )
                break
            if rounded != tuple(body.gains[f]):
                problems.append(
                    f"numeric_gains[{f}]: stored {_exact.to_str(body.numeric_gains[f])}, which "
                    f"rounds to {_exact.to_str(rounded)} at gain_digits = {body.gain_digits}, "
                    f"but the deployed gains[{f}] = {_exact.to_str(body.gains[f])}: the "
                    f"numeric figures would be of other gains than the proven ones"
                )
                break
        else:
            agreed.append("numeric_gains")
    models = {"sampled": SAMPLED_MODEL, "delay": DELAY_MODEL, "robust": ROBUST_MODEL}
    for section, model in models.items():
        if not isinstance(data.get(section), dict):
            continue
        stored = data[section].get("model")
        if stored != model:
            shown = "nothing" if stored is None else _quote(stored)
            problems.append(
                f"{section}.model: stored {shown}, but the claims are proven for the model "
                f"{_quote(model)}: certify again"
            )
        else:
            agreed.append(f"{section}.model")
    if spectra is None:  # the proof stopped before the loops: nothing more to compare
        return problems
    labels = {"formation": "D_f L_ff", "velocity": "H_ff"}
    if body.sampled is not None:
        current = body.fmt == CERTIFICATE_FORMAT
        for name in _LOOPS:
            rtol = EXACT_RTOL if current else spectra.rtol(name)
            field = f"sampled.max_period.{name}"
            stored = body.sampled["max_period"].get(name)
            fig = spectra.figures(name)
            if fig is None or (stored is None and not current):
                if fig is None and stored is not None:
                    problems.append(
                        f"{field}: stored {stored!r} s, but the eigenvalues of {labels[name]} "
                        f"cannot be enclosed at {spectra.prec} bits: no such number is proven"
                    )
                continue
            interval = fig["max_sample_period"]
            if stored is None or not _within(stored, interval, rtol):
                shown = "null" if stored is None else f"{stored!r} s"
                problems.append(
                    f"{field}: stored {shown}, recheck proves {_interval_text(interval)} s "
                    f"(min 2 Re λ/|λ|² over the rigorous eigenvalue enclosures of "
                    f"{labels[name]}); a stored number must be the one proven, to {rtol:.3g} "
                    f"relative: certify again"
                )
            else:
                agreed.append(field)
    if body.delay is not None:
        keep = 1 - _exact.rational(BOUND_RTOL)
        for name in _LOOPS:
            field = f"delay.{name}_bound"
            stored = body.delay[f"{name}_bound"]
            lower = spectra.delay_lower(name)
            if lower is None or not lower > 0:
                continue  # no positive bound is proven: the delay claim fails on its own
            if stored is not None and lower * keep <= stored <= lower:
                agreed.append(field)
                continue
            shown = "null" if stored is None else f"{stored} s"
            problems.append(
                f"{field}: stored {shown}, recheck proves τ_lo = {_rational_below(lower)} s "
                f"(four significant digits at or below the rigorous {_float(lower):.10g} s "
                f"of {labels[name]}); a stored bound must be the one proven: certify again"
            )
    return problems


# --------------------------------------------------- the figures of a whole certificate


def _figure(value, path: tuple) -> float:
    """A numeric figure: a number (``null``, as report.json writes an infinite one, is inf)."""
    if value is None:
        return math.inf
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _bad(path, f"{_describe(value)} is not a number")
    try:
        out = float(value)
    except OverflowError:
        raise _bad(path, f"{_describe(value)} is beyond the float range") from None
    if math.isnan(out):
        raise _bad(path, "NaN is not a number a certificate may hold")
    return out


def _read_whole(whole: dict, k: int) -> dict:
    """The numeric figures around a whole certificate's exact part, type-checked.

    Raises
    ------
    InputError
        A missing key, a wrong type or a list of the wrong length, naming the field.
    """
    out: dict = {}
    stable = _field(whole, "stable")
    if not isinstance(stable, bool):
        raise _bad(("stable",), f"{_describe(stable)} is not true or false")
    out["stable"] = stable
    exact_ok = _field(whole, "exact_ok")
    if exact_ok is not None and not isinstance(exact_ok, bool):
        raise _bad(("exact_ok",), f"{_describe(exact_ok)} is not true, false or null")
    out["exact_ok"] = exact_ok
    for key in _WHOLE_FIGURES:
        out[key] = _figure(_field(whole, key), (key,))
    limits = _object(_field(whole, "limits"), ("limits",))
    out["limits"] = {}
    for loop in _LOOPS:
        lim = _object(_field(limits, loop, ("limits",)), ("limits", loop))
        out["limits"][loop] = {
            key: _figure(_field(lim, key, ("limits", loop)), ("limits", loop, key))
            for key in _WHOLE_FIELDS[f"limits.{loop}"]
        }
    poles = _array(_field(whole, "poles"), ("poles",), 4 * k, "four poles per follower")
    out["poles"] = [
        complex(*(_figure(v, ("poles", i, j)) for j, v in enumerate(_array(p, ("poles", i), 2))))
        for i, p in enumerate(poles)
    ]
    offending = _array(_field(whole, "offending"), ("offending",))
    if len(offending) > 2 * k:
        raise _bad(("offending",), f"has {len(offending)} entries, more than the {2 * k} poles")
    out["offending"] = []
    for i, entry in enumerate(offending):
        path = ("offending", i)
        entry = _object(entry, path)
        lam = _array(_field(entry, "eigenvalue", path), (*path, "eigenvalue"), 2, "[re, im]")
        block = _field(entry, "block", path)
        if not isinstance(block, str):
            raise _bad((*path, "block"), f"{_describe(block)} is not a string")
        values = [_figure(v, (*path, "eigenvalue", j)) for j, v in enumerate(lam)]
        out["offending"].append((complex(*values), block))
    ly = _object(_field(whole, "lyapunov"), ("lyapunov",))
    for key in ("min_eig_P", "max_eig_AtP_PA", "residual"):
        _figure(_field(ly, key, ("lyapunov",)), ("lyapunov", key))
    method = _field(ly, "method", ("lyapunov",))
    if not isinstance(method, str):
        raise _bad(("lyapunov", "method"), f"{_describe(method)} is not a string")
    out["method"] = method
    _figure(_field(whole, "dcgain_error"), ("dcgain_error",))
    bound = _field(whole, "transient_bound")
    out["transient_bound"] = None
    if bound is not None:
        pair = _array(bound, ("transient_bound",), 2, "[K, α]")
        out["transient_bound"] = tuple(
            _figure(v, ("transient_bound", i)) for i, v in enumerate(pair)
        )
    seconds = _object(_field(whole, "seconds"), ("seconds",))
    for key, v in seconds.items():
        _figure(v, ("seconds", key))
    return out


#: The scalar figures of a whole certificate, and what each is.
_WHOLE_FIGURES = (
    "formation_margin",
    "velocity_margin",
    "delay_margin",
    "max_sample_period",
    "decay_rate",
)
_WHAT = {
    "margin": "min Re λ",
    "delay_margin": "min (π/2 − |arg λ|)/|λ|",
    "max_sample_period": "min 2 Re λ/|λ|²",
    "damping": "max |Im λ|/Re λ",
    "max_modulus": "max |λ|",
}
_BLOCKS = {"formation": "D_f L_ff (formation)", "velocity": "H_ff (velocity consensus)"}
_METHODS = (
    "whole loop (control.lyap)",
    "per block (scipy)",
    "per block (scipy Bartels-Stewart on D_f L_ff and H_ff)",
)


def _designed_loop(body: _Body, spectra: _Spectra) -> str:
    """The name in ``spectra`` of D_f L_ff with the designed gains (``numeric_gains``),
    added when they differ from the deployed ones; the deployed loop's otherwise."""
    f = body.followers
    if body.numeric_gains is None or all(body.numeric_gains[v] == body.gains[v] for v in f):
        return "formation"
    from . import _exact

    block = _exact.follower_block(body.n, f, body.sources, body.targets, body.weights)
    lff = _exact.unembed(block)
    d = body.numeric_gains
    spectra.loops["designed"] = [
        [_mul(d[f[r]], lff[r][c]) for c in range(len(f))] for r in range(len(f))
    ]
    return "designed"


def _compare_whole(figures: dict, body: _Body, spectra, steps: list, agreed: list) -> list:
    """A problem for every figure of a whole certificate that differs from the one
    re-derived from its exact data beyond ``NUMERIC_RTOL`` (see :func:`recheck`)."""
    problems = []
    ok = all(s["ok"] for s in steps)
    if figures["exact_ok"] is not ok:
        problems.append(
            f"exact_ok: stored {_quote(figures['exact_ok'])}, recheck proves "
            f"{_quote(ok)} (every claim proven): certify again"
        )
    else:
        agreed.append("exact_ok")
    if spectra is None:
        return problems
    designed = _designed_loop(body, spectra)
    of = {"formation": designed, "velocity": "velocity"}
    figs = {loop: spectra.figures(of[loop]) for loop in _LOOPS}
    if any(fig is None for fig in figs.values()):
        return problems  # no enclosures: the delay claims fail and say why
    gains = "deployed gains" if body.numeric_gains is None else "designed gains"
    label = {"formation": f"D_f L_ff (the {gains})", "velocity": "H_ff"}

    rtol = {loop: spectra.rtol(of[loop]) for loop in _LOOPS}

    def check(field, value, interval, what, tol, atol=0.0):
        if _within(value, interval, tol, atol):
            agreed.append(field)
            return
        problems.append(
            f"{field}: stored {value:.10g}, recheck proves {_interval_text(interval)} ({what} "
            f"over the rigorous eigenvalue enclosures); a stored figure must agree with it to "
            f"{tol:.3g} relative: certify again"
        )

    top = max(fig["max_modulus"][1] for fig in figs.values())
    tiny = 1e-9 * top if math.isfinite(top) else 0.0
    for loop in _LOOPS:
        fig, tol = figs[loop], rtol[loop]
        margin = f"{loop}_margin"
        check(margin, figures[margin], fig["margin"], f"min Re λ of {label[loop]}", tol, tiny)
        for key in _WHOLE_FIELDS[f"limits.{loop}"]:
            # |Im λ|/Re λ of a real eigenvalue is 0: its float error is absolute
            damped = 1 + fig["damping"][1] if math.isfinite(fig["damping"][1]) else 0.0
            atol = tol * damped if key == "damping" else 0.0
            what = f"{_WHAT[key]} of {label[loop]}"
            value = figures["limits"][loop][key]
            check(f"limits.{loop}.{key}", value, fig[key], what, tol, atol)
    both = {
        key: tuple(min(figs[loop][key][j] for loop in _LOOPS) for j in (0, 1))
        for key in ("margin", "delay_margin", "max_sample_period")
    }
    tol = max(rtol.values())
    for key in ("delay_margin", "max_sample_period"):
        check(key, figures[key], both[key], f"{_WHAT[key]} of both loops", tol)
    check("decay_rate", figures["decay_rate"], both["margin"], "min Re λ of both", tol, tiny)
    verdicts = [figs[loop]["stable"] for loop in _LOOPS]
    stable = False if False in verdicts else (None if None in verdicts else True)
    if stable is not None and figures["stable"] is not stable:
        problems.append(
            f"stable: stored {_quote(figures['stable'])}, recheck proves {_quote(stable)} "
            f"(every eigenvalue of {label['formation']} and H_ff in Re λ > 0): certify again"
        )
    elif stable is not None:
        agreed.append("stable")
    problems += _compare_poles(figures["poles"], spectra, of, rtol, tiny, agreed)
    problems += _compare_offending(figures["offending"], spectra, of, figs, rtol, tiny, agreed)
    bound = figures["transient_bound"]
    if bound is not None:
        k_bound, alpha = bound
        fastest = both["margin"][1]
        if not (k_bound >= 1 and 0 < alpha <= fastest * (1 + tol) + tiny):
            problems.append(
                f"transient_bound: stored (K, α) = ({k_bound:.6g}, {alpha:.6g}), but "
                f"‖x(t)‖ <= K·exp(−α t)·‖x(0)‖ needs K >= 1 and 0 < α <= the decay rate "
                f"{_interval_text(both['margin'])} recheck proves: certify again"
            )
        else:
            agreed.append("transient_bound")
    if figures["method"] not in _METHODS:
        problems.append(
            f"lyapunov.method: stored {_quote(figures['method'])}, not a method lapform "
            f"uses ({', '.join(map(_quote, _METHODS))}): certify again"
        )
    return problems


def _negated_poles(spectra: _Spectra, of: dict, rtol: dict) -> list[tuple[complex, float]]:
    """The loop's poles −λ as ``(centre, tolerance)``: −λ and −conj(λ) of D_f L_ff (the
    real state space), −μ of H_ff (a ball of the characteristic-polynomial route already
    stands for the conjugates too); the tolerance is the ball's radius and ``rtol`` of
    its loop relative to |λ|."""
    out = []
    for loop in _LOOPS:
        balls, isolated = spectra.enclosures(of[loop])
        for b in balls:
            z = complex(float(b.real.mid()), float(b.imag.mid()))
            tol = float(b.rad()) + rtol[loop] * abs(z)
            out.append((-z, tol))
            if loop == "formation" and isolated:
                out.append((-z.conjugate(), tol))
    return out


def _compare_poles(poles: list, spectra, of: dict, rtol: dict, tiny: float, agreed) -> list:
    """Every stored pole near a pole of the enclosures, and every such pole near one."""
    from scipy.spatial import cKDTree

    expected = _negated_poles(spectra, of, rtol)
    centres = np.array([[z.real, z.imag] for z, _ in expected])
    stored = np.array([[z.real, z.imag] for z in poles]).reshape(-1, 2)
    if not np.all(np.isfinite(stored)):
        return ["poles: a stored pole is not finite: certify again"]
    # the k-d tree squares distances: scale coordinates beyond ~1e150 by a power of two
    # (exact), and distances back (an overflow to inf is "not near", as it should be)
    top = max(np.abs(stored).max(initial=0.0), np.abs(centres).max(initial=0.0))
    scale = 2.0 ** math.frexp(top)[1] if top > 1e150 else 1.0
    centres, stored = centres / scale, stored / scale

    dist, idx = cKDTree(centres).query(stored)
    dist = dist * scale
    for i, (d, j) in enumerate(zip(dist, idx, strict=True)):
        z, slack = expected[j]
        if d > slack + tiny:
            return [
                f"poles[{i}]: stored {poles[i]:.6g}, recheck proves no pole there "
                f"(the nearest is {z:.6g}, −λ of D_f L_ff or H_ff over the rigorous "
                f"enclosures): certify again"
            ]
    dist, _ = cKDTree(stored).query(centres)
    dist = dist * scale
    for (z, slack), d in zip(expected, dist, strict=True):
        if d > slack + tiny:
            return [
                f"poles: none stored near {z:.6g}, a pole recheck proves (−λ of D_f L_ff or "
                f"H_ff over the rigorous enclosures): certify again"
            ]
    agreed.append("poles")
    return []


def _compare_offending(offending: list, spectra, of, figs, rtol: dict, tiny, agreed) -> list:
    """The stored unstable eigenvalues: of a loop re-proven unstable, and none of a stable one."""
    problems = []
    named = {loop: [] for loop in _LOOPS}
    for i, (lam, block) in enumerate(offending):
        loop = next((name for name, text in _BLOCKS.items() if text == block), None)
        if loop is None:
            problems.append(
                f"offending[{i}].block: stored {_quote(block)}, not a block of the loop "
                f"({', '.join(map(_quote, _BLOCKS.values()))})"
            )
            continue
        named[loop].append((i, lam))
    for loop, entries in named.items():
        verdict = figs[loop]["stable"]
        if verdict is True and entries:
            i, lam = entries[0]
            problems.append(
                f"offending[{i}]: stored λ = {lam:.6g} of {_BLOCKS[loop]}, but recheck proves "
                f"every eigenvalue of that block in Re λ > 0: certify again"
            )
        elif verdict is False and not entries:
            problems.append(
                f"offending: stored no eigenvalue of {_BLOCKS[loop]}, but recheck proves one "
                f"in Re λ <= 0: certify again"
            )
        elif verdict is False:
            balls, _ = spectra.enclosures(of[loop])
            for i, lam in entries:
                near = min(
                    abs(lam - complex(float(b.real.mid()), float(b.imag.mid()))) - float(b.rad())
                    for b in balls
                )
                if lam.real > tiny or near > rtol[loop] * abs(lam) + tiny:
                    problems.append(
                        f"offending[{i}]: stored λ = {lam:.6g}, not an eigenvalue of "
                        f"{_BLOCKS[loop]} in Re λ <= 0 as recheck encloses them: certify again"
                    )
                    break
    if not problems and all(figs[loop]["stable"] is not None for loop in _LOOPS):
        agreed.append("offending")
    return problems
