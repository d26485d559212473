"""Deployment regions for the spectrum of D_f L_ff, and the limits a design can take.

A robot team does not run the continuous law of eq. 11: its network delays the
feedback, its loop samples it, its actuators saturate. Each of these is a condition on
the eigenvalues λ of M = D_f L_ff (:ref:`concepts-deployment`):

- uniform delay τ on the feedback term, ṗ_f(t) = γ_f(t) − M p_f(t − τ) − …: each mode
  obeys s + λ e^{−sτ} = 0, stable for every τ < τ*(λ) = (π/2 − |arg λ|)/|λ| (exact for
  any M: in a Schur basis the delayed loop is triangular, mode by mode);
- sample period h, forward Euler or a zero-order hold on the single integrator
  (p[k+1] = p[k] + h u[k]): the sampled loop is I − hM, stable iff |1 − hλ| < 1, i.e.
  h < 2 Re λ / |λ|²;
- damping sector |Im λ| ≤ c·Re λ;
- speed |λ| ≤ ρ.

The delay, sample-period and modulus conditions scale with D (scaling D by s > 0 scales
every λ by s); the sector does not.

References
----------
.. [1] R. Olfati-Saber and R. M. Murray, "Consensus problems in networks of agents with
   switching topology and time-delays", IEEE TAC 49(9), 2004.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg

from ..exceptions import InputError, LapformWarning
from ._spectrum import follower_block, follower_gains, loop_eigvals

if TYPE_CHECKING:
    from ._robust import RobustMargin

__all__ = ["DeploymentLimits", "Region", "deployment_limits", "spectrum_limits"]

HALF_PI = math.pi / 2


#: Range of the region's values (s, 1/s or a slope): outside it their products with a
#: spectrum's scale overflow or underflow, and the limits computed from them are wrong.
VALUE_RANGE = (1e-12, 1e12)
#: Largest slack (the design then holds 1 + MAX_SLACK times the delay and period).
MAX_SLACK = 100.0


def _positive(value, name: str, *, allow_none: bool = True) -> float | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"{name} must be a positive number, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{name} must be a positive finite number, got {value}")
    low, high = VALUE_RANGE
    if not low <= value <= high:
        raise InputError(f"{name} must be between {low:g} and {high:g}, got {value:g}")
    return value


@dataclass(frozen=True)
class Region:
    """Where the eigenvalues of D_f L_ff must lie for the robots the design is for.

    Attributes
    ----------
    delay : float or None
        Uniform feedback delay τ (s): |arg λ| + τ'|λ| ≤ π/2 with τ' = (1 + slack)·τ.
    sample_period : float or None
        Sample period h (s) of a forward-Euler / zero-order-hold loop:
        |1 − h'λ| ≤ 1 with h' = (1 + slack)·h.
    damping : float or None
        Sector slope c > 0: |Im λ| ≤ c·Re λ.
    max_modulus : float or None
        |λ| ≤ ρ (1/s): bounds the fastest mode, hence the command a unit error asks for.
    slack : float
        Relative robustness on the two physical quantities: the design stays stable for
        delays and sample periods up to (1 + slack) times the given ones. Default 0.1.
    """

    delay: float | None = None
    sample_period: float | None = None
    damping: float | None = None
    max_modulus: float | None = None
    slack: float = 0.1

    def __post_init__(self):
        for name in ("delay", "sample_period", "damping", "max_modulus"):
            object.__setattr__(self, name, _positive(getattr(self, name), name))
        slack = self.slack
        if isinstance(slack, bool) or not isinstance(slack, (int, float, np.integer, np.floating)):
            raise InputError(f"slack must be a number >= 0, got {slack!r}")
        if not (math.isfinite(slack) and 0 <= slack <= MAX_SLACK):
            raise InputError(f"slack must be a number between 0 and {MAX_SLACK:g}, got {slack}")
        object.__setattr__(self, "slack", float(slack))

    @property
    def active(self) -> bool:
        """Whether any condition is set."""
        return any(
            v is not None for v in (self.delay, self.sample_period, self.damping, self.max_modulus)
        )

    def scale_caps(self, lam: np.ndarray, *, each: bool = False) -> dict:
        """For each scaling condition, the largest factor s with s·λ inside it.

        Assumes every Re λ > 0. Conditions not set are left out. With ``each``, arrays
        of the factor for every eigenvalue on its own instead of the spectrum's minimum.
        """
        r = np.abs(lam)
        low = (lambda v: v) if each else (lambda v: float(np.min(v)))
        caps = {}
        if self.delay is not None:
            tau = self.delay * (1 + self.slack)
            caps["delay"] = low((HALF_PI - np.abs(np.angle(lam))) / (tau * r))
        if self.sample_period is not None:
            h = self.sample_period * (1 + self.slack)
            caps["sample_period"] = low(2 * lam.real / (h * r**2))
        if self.max_modulus is not None:
            caps["max_modulus"] = (
                self.max_modulus / r if each else float(self.max_modulus / r.max())
            )
        return caps

    def scale_factor(self, lam: np.ndarray, *, safety: float = 0.0) -> float | None:
        """The factor s <= 1 that scales a stable spectrum ``lam`` into the region.

        ``None`` when ``lam`` breaks the damping sector, which no scaling mends. With
        ``safety`` the factor keeps that relative distance inside the boundary.
        """
        if self.damping is not None and np.any(np.abs(lam.imag) > self.damping * lam.real):
            return None
        caps = self.scale_caps(lam)
        return min(1.0, min(caps.values()) * (1 - safety)) if caps else 1.0

    def violations(self, lam: np.ndarray, *, rtol: float = 1e-9) -> list[str]:
        """Each condition the spectrum ``lam`` breaks, as a sentence; empty when inside.

        The delay and the sample period must lie strictly below the spectrum's limits
        (at the limit a mode is marginal: a root on the imaginary axis, |1 − hλ| = 1);
        the sector and the modulus may be met with equality, to ``rtol``.
        """
        out = []
        if lam.real.min() <= 0:
            out.append(f"unstable: min Re λ = {lam.real.min():.4g} <= 0")
            return out
        lim = spectrum_limits(lam)

        def needed(value: float) -> str:
            if not self.slack:
                return f"{value:g} s"
            return f"{value * (1 + self.slack):.4g} s (= {value:g} s x (1 + slack {self.slack:g}))"

        if self.delay is not None:
            need = self.delay * (1 + self.slack)
            if not lim["delay_margin"] > need:
                out.append(
                    f"delay: delay margin {lim['delay_margin']:.4g} s <= {needed(self.delay)}"
                )
        if self.sample_period is not None:
            need = self.sample_period * (1 + self.slack)
            if not lim["max_sample_period"] > need:
                out.append(
                    f"sample_period: max sample period {lim['max_sample_period']:.4g} s <= "
                    f"{needed(self.sample_period)}"
                )
        if self.damping is not None and lim["damping"] > self.damping * (1 + rtol):
            out.append(f"damping: max |Im λ|/Re λ = {lim['damping']:.4g} > {self.damping:g}")
        if self.max_modulus is not None and lim["max_modulus"] > self.max_modulus * (1 + rtol):
            out.append(f"max_modulus: max |λ| = {lim['max_modulus']:.4g} > {self.max_modulus:g}")
        return out

    def to_dict(self) -> dict:
        """JSON-safe form."""
        return {
            "delay": self.delay,
            "sample_period": self.sample_period,
            "damping": self.damping,
            "max_modulus": self.max_modulus,
            "slack": self.slack,
        }

    def describe(self) -> str:
        """One line naming the conditions, e.g. ``"delay 0.05 s, sample period 0.033 s"``."""
        parts = []
        if self.delay is not None:
            parts.append(f"delay {self.delay:g} s")
        if self.sample_period is not None:
            parts.append(f"sample period {self.sample_period:g} s")
        if self.damping is not None:
            parts.append(f"damping |Im λ| <= {self.damping:g} Re λ")
        if self.max_modulus is not None:
            parts.append(f"|λ| <= {self.max_modulus:g}")
        if self.delay is not None or self.sample_period is not None:
            parts.append(f"slack {self.slack:g}")
        return ", ".join(parts) if parts else "no region"


def as_region(region=None, **conditions) -> Region:
    """A :class:`Region` from a Region, a dict, or keyword conditions (None: no region)."""
    if region is None:
        return Region(**{k: v for k, v in conditions.items() if v is not None})
    given = sorted(k for k, v in conditions.items() if v is not None)
    if given:
        raise InputError(
            f"give the region either as region=... or as keywords, not both (got "
            f"region= and {', '.join(given)}); put {', '.join(given)} in the region"
        )
    if isinstance(region, Region):
        return region
    if isinstance(region, dict):
        unknown = set(region) - {"delay", "sample_period", "damping", "max_modulus", "slack"}
        if unknown:
            raise InputError(
                f"region: unknown key(s) {sorted(unknown)}; use delay, sample_period, "
                f"damping, max_modulus, slack"
            )
        return Region(**region)
    raise InputError(f"region must be a Region or a dict, got {type(region).__name__}")


def spectrum_limits(lam: np.ndarray) -> dict[str, float]:
    """The four deployment numbers of a spectrum with every Re λ > 0.

    ``delay_margin`` min (π/2 − |arg λ|)/|λ|, ``max_sample_period`` min 2 Re λ/|λ|²,
    ``damping`` max |Im λ|/Re λ, ``max_modulus`` max |λ|; for an unstable spectrum the
    first two are 0 and damping is inf.
    """
    lam = np.asarray(lam, dtype=complex)
    r = np.abs(lam)
    if lam.size == 0:
        return {
            "delay_margin": math.inf,
            "max_sample_period": math.inf,
            "damping": 0.0,
            "max_modulus": 0.0,
        }
    if lam.real.min() <= 0:
        return {
            "delay_margin": 0.0,
            "max_sample_period": 0.0,
            "damping": math.inf,
            "max_modulus": float(r.max()),
        }
    return {
        "delay_margin": float(np.min((HALF_PI - np.abs(np.angle(lam))) / r)),
        # 2 Re λ/|λ|² as 2 cos(arg λ)/|λ|: |λ|² would overflow or underflow first
        "max_sample_period": float(np.min(2 * (lam.real / r) / r)),
        "damping": float(np.max(np.abs(lam.imag) / lam.real)),
        "max_modulus": float(r.max()),
    }


@dataclass(frozen=True)
class DeploymentLimits:
    """What a gain choice allows on real robots (one loop, M = D_f L_ff).

    Attributes
    ----------
    margin : float
        min Re λ(M) (1/s).
    delay_margin : float
        The largest uniform feedback delay (s) the loop tolerates.
    max_sample_period : float
        The largest forward-Euler / zero-order-hold sample period (s).
    damping : float
        max |Im λ| / Re λ.
    max_modulus : float
        max |λ| (1/s).
    transient_peak : float
        max over t of ‖exp(−M t)‖₂: how far a unit initial error can grow first (NaN
        when the transient was not computed, see ``transient_norm``).
    transient_path : float
        ∫₀^∞ ‖M exp(−M t)‖₂ dt (m per unit error): a bound on the length of the path the
        followers' stacked error vector travels from any initial error of norm 1 (for
        the paper's D2 the bound is 16.9, and the worst initial error a search found
        travels 16.5); a speed-limited robot drives this path, whatever the scale of D.
    transient_norm : str or None
        ``"2"``: both transient numbers are in the spectral norm; ``None``: the transient
        was not computed (more than TRANSIENT_MAX_FOLLOWERS followers by default, or
        ``transient=False``).
    robust : RobustMargin or None
        What the loop keeps under relative gain errors and saturation scalings, when
        asked for (``relative_error`` or ``min_scaling``; :func:`~lapform.robust_margin`).
    """

    margin: float
    delay_margin: float
    max_sample_period: float
    damping: float
    max_modulus: float
    transient_peak: float
    transient_path: float
    transient_norm: str | None = "2"
    robust: RobustMargin | None = None

    def summary(self) -> str:
        """A short human-readable account."""
        text = self._head()
        if self.robust is not None:
            text += "\n" + self.robust.summary()
        return text

    def _head(self) -> str:
        head = (
            f"margin {self.margin:.4g} 1/s, delay margin {self.delay_margin:.4g} s, "
            f"max sample period {self.max_sample_period:.4g} s, damping "
            f"{self.damping:.3g}, max |λ| {self.max_modulus:.4g}; "
        )
        if self.transient_norm is None:
            return head + "transient not computed (deployment_limits(transient=True))"
        return (
            head + f"transient peak {self.transient_peak:.3g}, path "
            f"{self.transient_path:.3g} m per unit error"
        )

    def to_dict(self) -> dict:
        """JSON-safe form."""
        return {
            "margin": self.margin,
            "delay_margin": self.delay_margin,
            "max_sample_period": self.max_sample_period,
            "damping": self.damping,
            "max_modulus": self.max_modulus,
            "transient_peak": None if math.isnan(self.transient_peak) else self.transient_peak,
            "transient_path": None if math.isnan(self.transient_path) else self.transient_path,
            "transient_norm": self.transient_norm,
            "robust": None if self.robust is None else self.robust.to_dict(),
        }


#: Followers up to which :func:`deployment_limits` computes the transient by default:
#: each of its several hundred time points costs two k x k products and one or two SVDs
#: (seeded designed teams on one core: 0.5 s at 60 robots, 4.9 s at 120, 12.8 s at 200;
#: a quarter of the time the previous grid of 256 trapezoidal steps per segment took),
#: while the spectral numbers are cheap at any size (block by block above 2000 followers).
TRANSIENT_MAX_FOLLOWERS = 200
#: Steps per segment of the transient's time grid (each segment's step twice the last).
TRANSIENT_STEPS = 64


def _transient(m: np.ndarray, margin: float, rho: float) -> tuple[float, float]:
    """Peak of ‖exp(−Mt)‖₂ and ∫‖M exp(−Mt)‖₂ dt, on a grid of doubling steps.

    Segments of TRANSIENT_STEPS equal steps, each segment's step twice the last (its
    propagator the square of the last), from dt₀ = 0.08/max|λ| (80 points per period of
    the fastest mode) up to 40/margin, so every time scale of the loop gets the same
    resolution; Simpson's rule on each segment (the tail past
    40/margin is below e⁻⁴⁰ of the start). Once a segment's step has ‖e^{−M dt}‖ ≤ 1
    after the peak, ‖Φ‖ can only fall, and it is no longer evaluated. The peak is
    refined between the grid points either side of the largest sample by a bounded
    scalar search. Against a grid of 1024 steps per segment and against closed forms,
    the path agrees to 2e-4 where the norm has a kink (two singular values crossing) and
    to 1e-5 elsewhere, the refined peak to 1e-6.
    """
    from scipy.optimize import minimize_scalar

    def nrm(x):
        return float(np.linalg.norm(x, 2))

    t_end = 40.0 / margin
    head = nrm(m)
    dt = 0.08 / rho
    step = scipy.linalg.expm(-m * dt)
    phi = np.eye(m.shape[0], dtype=complex)
    peak, size, bracket = 1.0, 1.0, None
    settled = False  # ‖Φ‖ can no longer exceed the peak
    path = 0.0
    t = 0.0
    while t < t_end:
        settled = settled or (size <= peak and nrm(step) <= 1.0)
        vals = np.empty(TRANSIENT_STEPS + 1)
        vals[0] = head
        for i in range(TRANSIENT_STEPS):
            nxt = phi @ step
            if not settled:
                size = nrm(nxt)
                if size > peak:
                    # searched later between the grid points either side of this one
                    peak, bracket = size, (phi, dt)
            vals[i + 1] = nrm(m @ nxt)
            phi = nxt
            t += dt
        path += dt / 3 * (vals[0] + vals[-1] + 4 * vals[1:-1:2].sum() + 2 * vals[2:-1:2].sum())
        head = vals[-1]
        step = step @ step
        dt *= 2
    if bracket is not None:
        left, width = bracket[0], 2 * bracket[1]
        # over the bracket's fraction σ = s/width: Brent's arithmetic in seconds would
        # overflow for a loop whose time scale is 1e200 s (gains of 1e-200)
        found = minimize_scalar(
            lambda sigma: -nrm(left @ scipy.linalg.expm(-m * (sigma * width))),
            bounds=(0.0, 1.0),
            method="bounded",
            options={"xatol": 1e-4},
        )
        peak = max(peak, -float(found.fun))
    return float(peak), float(path)


def deployment_limits(
    laplacian,
    gains,
    *,
    leaders=None,
    transient: bool | None = None,
    relative_error: float | None = None,
    min_scaling: float | None = None,
) -> DeploymentLimits:
    """Delay margin, sample-period bound, damping, speed and transient of a gain choice.

    Parameters
    ----------
    laplacian : ComplexLaplacian or (n, n) array_like or scipy.sparse array
        The complex Laplacian L (or, for the velocity loop, the real H with unit gains).
    gains : GainDesign or array_like of complex
        n gains (one per agent) or the k followers' gains.
    leaders : pair of int, optional
    transient : bool, optional
        Compute the transient (peak and path). Default: up to TRANSIENT_MAX_FOLLOWERS
        (200) followers; above, its O(k³) cost per time point is skipped unless asked
        for, and the transient fields are NaN.
    relative_error, min_scaling : float, optional
        When either is given, ``robust`` holds :func:`~lapform.robust_margin` at them
        (the other one at its neutral value: 0 or 1).

    Returns
    -------
    DeploymentLimits

    Raises
    ------
    InputError
        The loop is not stable (its limits are undefined), or malformed input (such as a
        plain matrix whose leader rows are not zero, or whose rows do not sum to zero).

    Notes
    -----
    The delay model is a uniform delay τ on the whole feedback term; for it the bound is
    exact for any M (det(sI + e^{−sτ}M) = Π(s + λ_j e^{−sτ}) in a Schur basis). Up to
    2000 followers the spectrum is one dense eigen-decomposition (the numbers
    ``numpy.linalg.eigvals`` gives); above, it is computed block by block over the
    strongly connected components of the follower graph (M is block triangular in
    their order), so the four spectral numbers of a sparse team of 10^5 robots take a
    fraction of a second and never densify the loop. The transient needs the whole
    dense M: two k x k products and one or two SVDs at each of several hundred time
    points.

    Examples
    --------
    >>> import lapform
    >>> L2 = lapform.load_scenario("paper-six").position_laplacian
    >>> lim = lapform.deployment_limits(L2, [1, 1, -4j, -2, -2j, 1])
    >>> round(lim.delay_margin, 4), round(lim.max_sample_period, 3)
    (0.0115, 0.023)
    >>> round(lim.transient_peak, 3), round(lim.transient_path, 1)
    (1.794, 16.9)
    """
    if transient is not None and not isinstance(transient, (bool, np.bool_)):
        raise InputError(f"transient must be True, False or None, got {transient!r}")
    from ._robust import check_min_scaling, check_relative_error

    if relative_error is not None:
        check_relative_error(relative_error)
    if min_scaling is not None:
        check_min_scaling(min_scaling)
    ff, f, _ = follower_block(laplacian, leaders, sparse=True)
    d = follower_gains(gains, f.size + 2, f)
    lam = loop_eigvals(ff, d)
    if not np.all(np.isfinite(lam)) or lam.real.min() <= 0:
        raise InputError(
            f"the loop is not stable (min Re λ = {lam.real.min():.4g}); deployment limits "
            f"are defined for a stable design only"
        )
    lim = spectrum_limits(lam)
    k = f.size
    if transient is None:
        transient = k <= TRANSIENT_MAX_FOLLOWERS
    peak = path = math.nan
    if transient:
        if k > TRANSIENT_MAX_FOLLOWERS:
            warnings.warn(
                f"deployment_limits: the transient of {k} followers works on the dense "
                f"{k} x {k} loop, O(k³) at each of a few hundred time points",
                LapformWarning,
                stacklevel=2,
            )
        peak, path = _transient(
            d[:, None] * ff.toarray(), float(lam.real.min()), lim["max_modulus"]
        )
    robust = None
    if relative_error is not None or min_scaling is not None:
        from ._robust import robust_margin

        robust = robust_margin(
            laplacian,
            gains,
            leaders=leaders,
            relative_error=0.0 if relative_error is None else relative_error,
            min_scaling=1.0 if min_scaling is None else min_scaling,
        )
    return DeploymentLimits(
        margin=float(lam.real.min()),
        transient_peak=peak,
        transient_path=path,
        transient_norm="2" if transient else None,
        robust=robust,
        **lim,
    )
