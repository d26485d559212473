"""A trust-region sequential LP over the active eigenvalues: a nonsmooth local polish."""

from __future__ import annotations

import math
import time

import numpy as np

from ._spectrum import eig_and_gradients as _eig_and_gradients
from ._spectrum import eig_gradients as _eig_gradients
from ._spectrum import margin as _margin

__all__: list[str] = []


def slp_polish(a, bound, d, *, deadline, max_iter=400):
    """Trust-region sequential LP on the epigraph of the active eigenvalues.

    Each step maximises t subject to the linearised Re λ_j >= t for every eigenvalue
    within reach of the minimum (so eigenvalues that cross are handled together), a box
    trust region and an outer octagon of each disk |d_i| <= bound; steps that do not
    raise the true margin shrink the region. A nonsmooth local method: it ends at a
    point where no direction raises every active eigenvalue at once.
    """
    from scipy.optimize import linprog

    k = a.shape[0]
    theta = np.arange(8) * np.pi / 4
    cos, sin = np.cos(theta), np.sin(theta)
    margin = _margin(a, d)
    radius = 0.05 * bound
    steps = 0
    for _ in range(max_iter):
        if time.perf_counter() > deadline or radius < 1e-7 * bound:
            break
        try:
            lam, g = _eig_gradients(a, d)
        except np.linalg.LinAlgError:
            break
        re = lam.real
        spread = max(float(np.abs(g).max()) * radius * 2.0, 1e-12)
        act = np.flatnonzero(re <= margin + spread)
        # maximise t  <=>  minimise −t over z = (Δa, Δb, t)
        grad_re = np.hstack([g[:, act].real.T, -g[:, act].imag.T])
        a_act = np.hstack([-grad_re, np.ones((act.size, 1))])
        b_act = re[act]
        rows = np.zeros((8 * k, 2 * k + 1))
        idx = np.arange(k)
        for q in range(8):
            rows[q * k + idx, idx] = cos[q]
            rows[q * k + idx, k + idx] = sin[q]
        b_disk = bound - (np.outer(cos, d.real) + np.outer(sin, d.imag)).ravel()
        c = np.zeros(2 * k + 1)
        c[-1] = -1.0
        res = linprog(
            c,
            A_ub=np.vstack([a_act, rows]),
            b_ub=np.concatenate([b_act, b_disk]),
            bounds=[(-radius, radius)] * (2 * k) + [(None, None)],
            method="highs",
        )
        steps += 1
        if res.status != 0:
            radius *= 0.5
            continue
        step = res.x[: 2 * k]
        trial = d + step[:k] + 1j * step[k:]
        mag = np.abs(trial)
        trial = np.where(mag > bound, trial * (bound / np.maximum(mag, 1e-300)), trial)
        new = _margin(a, trial)
        if new > margin:
            d, margin = trial, new
            radius = min(radius * 1.5, bound)
        else:
            radius *= 0.5
    return d, margin, steps


def sector_restore(a, bound, d, damping, *, max_evals, aim=0.5):
    """Gauss-Newton steps from a stable D into the damping sector |Im λ| <= c·Re λ.

    Each step is the least-norm solution of the linearised equations
    |Im λ_j| − c'·Re λ_j = 0 over the eigenvalues outside the narrower sector c' =
    ``aim``·c (2k real unknowns, one equation per eigenvalue), halved until the worst
    ratio max |Im λ|/Re λ falls while every Re λ stays positive; D is scaled to the
    bound after each step (the sector does not change with scale). Stops inside c', at
    a step that does not help, or after ``max_evals`` eigen-decompositions.

    The worst ratio, not the sum of squared residuals, decides a step: with the
    Armijo condition on ‖r‖² the steps also moved into the sector, but on two of five
    seeded 60-robot teams (sector 0.7 times the design's own damping) to points of
    margin 0.001-0.2, from which the search inside the sector did not recover.

    Returns ``(d, ratio, evals)``: the last point, its max |Im λ|/Re λ (inf when it is
    not stable) and the eigen-decompositions spent.
    """
    target = aim * damping
    k = a.shape[0]

    def ratio(lam):
        return float(np.max(np.abs(lam.imag) / lam.real)) if lam.real.min() > 0 else np.inf

    try:
        lam, g = _eig_and_gradients(a, d)
    except np.linalg.LinAlgError:
        return d, np.inf, 1
    evals = 1
    worst = ratio(lam)
    while worst > target and g is not None and math.isfinite(worst) and evals < max_evals:
        excess = np.abs(lam.imag) - target * lam.real
        act = np.flatnonzero(excess > 0)
        gt = g[:, act].T  # ∂λ_j/∂d_i over the active eigenvalues
        # over x = (Re d, Im d): ∂Re λ = [Re G, −Im G], ∂Im λ = [Im G, Re G]
        d_re = np.hstack([gt.real, -gt.imag])
        d_im = np.hstack([gt.imag, gt.real])
        jac = np.sign(lam.imag[act])[:, None] * d_im - target * d_re
        step = -np.linalg.lstsq(jac, excess[act], rcond=None)[0]
        step = step[:k] + 1j * step[k:]
        t = 1.0
        while evals < max_evals and t > 1e-4:
            trial = d + t * step
            trial = trial / max(1.0, float(np.abs(trial).max()) / bound)
            try:
                lam_t, g_t = _eig_and_gradients(a, trial)
            except np.linalg.LinAlgError:
                lam_t, g_t = None, None
            evals += 1
            if lam_t is not None and ratio(lam_t) < worst:
                d, lam, g, worst = trial, lam_t, g_t, ratio(lam_t)
                break
            t *= 0.5
        else:
            break
    return d, worst, evals
