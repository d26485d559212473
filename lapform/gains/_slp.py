"""A trust-region sequential LP over the active eigenvalues: a nonsmooth local polish."""

from __future__ import annotations

import time

import numpy as np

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
