"""CasADi/IPOPT on a soft-min of the real parts of the eigenvalues of D_f L_ff.

IPOPT (L-BFGS Hessian) sees the soft-min and its gradient through CasADi callbacks; the
disk constraints |d_i|² <= bound² are explicit. Every run stops on an iteration count;
the wall-time cap is only a safety net.
"""

from __future__ import annotations

import time

import numpy as np

from ._slp import slp_polish
from ._spectrum import margin as _margin

__all__: list[str] = []


class _SoftMin:
    """Soft-min of the real parts of λ(diag(d) A) with its gradient in (Re d, Im d).

    Keeps the best true margin seen among feasible points (|d_i| <= bound).
    """

    def __init__(self, a: np.ndarray, bound: float):
        self.a = a
        self.k = a.shape[0]
        self.bound = bound
        self.tau = 1.0
        self.best_x = None
        self.best_margin = -np.inf
        self.evals = 0
        self._cache = (None, None)

    def __call__(self, x: np.ndarray):
        if self._cache[0] is not None and np.array_equal(self._cache[0], x):
            return self._cache[1]
        k = self.k
        d = x[:k] + 1j * x[k:]
        m = d[:, None] * self.a
        self.evals += 1
        try:
            lam, right = np.linalg.eig(m)
            left_h = np.linalg.inv(right)  # rows are left eigenvectors with yᴴx = 1
        except np.linalg.LinAlgError:
            out = (1e6, np.zeros(2 * k))
            self._cache = (x.copy(), out)
            return out
        re = lam.real
        margin = float(re.min())
        if margin > self.best_margin and np.all(np.abs(d) <= self.bound * (1 + 1e-9)):
            self.best_margin = margin
            self.best_x = x.copy()
        z = -(re - margin) / self.tau
        w = np.exp(z)
        w /= w.sum()
        value = margin - self.tau * np.log(np.sum(np.exp(z)))
        # dλ_j/dd_i = conj(y_ij)·(A x_j)_i with yᴴx = 1
        g = left_h.T * (self.a @ right)
        gw = g @ w
        grad = np.concatenate([gw.real, -gw.imag])
        out = (-value, -grad)
        self._cache = (x.copy(), out)
        return out


def _casadi_objective(soft: _SoftMin):
    import casadi as ca

    n = 2 * soft.k

    class _Jac(ca.Callback):
        def __init__(self, name, opts=None):
            ca.Callback.__init__(self)
            self.construct(name, opts or {})

        def get_n_in(self):
            return 2

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(n, 1) if i == 0 else ca.Sparsity.dense(1, 1)

        def get_sparsity_out(self, i):
            return ca.Sparsity.dense(1, n)

        def eval(self, arg):
            return [ca.DM(soft(np.array(arg[0]).ravel())[1]).T]

    class _Obj(ca.Callback):
        def __init__(self, name, opts=None):
            ca.Callback.__init__(self)
            self.construct(name, opts or {})

        def get_n_in(self):
            return 1

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(n, 1)

        def get_sparsity_out(self, i):
            return ca.Sparsity.dense(1, 1)

        def eval(self, arg):
            return [soft(np.array(arg[0]).ravel())[0]]

        def has_jacobian(self):
            return True

        def get_jacobian(self, name, inames, onames, opts):
            self._jac = _Jac(name, opts)
            return self._jac

    return _Obj("softmin_margin")


def _ipopt_run(solver_cache, soft, a, bound, x0, rel, max_iter, deadline):
    """One IPOPT solve of the soft-min problem at temperature ``rel`` × spectrum scale."""
    import casadi as ca

    k = a.shape[0]
    remaining = deadline - time.perf_counter()
    d0 = x0[:k] + 1j * x0[k:]
    lam = np.linalg.eigvals(d0[:, None] * a)
    soft.tau = rel * max(float(np.median(np.abs(lam))), 1e-12)
    soft._cache = (None, None)
    x = ca.MX.sym("x", 2 * k)
    solver = ca.nlpsol(
        "gains",
        "ipopt",
        {"x": x, "f": solver_cache["objective"](x), "g": x[:k] ** 2 + x[k:] ** 2},
        {
            "ipopt.print_level": 0,
            "print_time": 0,
            "ipopt.sb": "yes",
            "ipopt.hessian_approximation": "limited-memory",
            "ipopt.max_iter": max_iter,
            "ipopt.tol": 1e-7,
            # a safety cap only: runs stop on max_iter
            "ipopt.max_wall_time": max(remaining, 0.01),
        },
    )
    res = solver(x0=x0, lbg=-np.inf, ubg=bound**2)
    stats = solver.stats()
    xn = np.array(res["x"]).ravel()
    over = np.abs(xn[:k] + 1j * xn[k:]).max() / bound
    if over > 1:  # IPOPT's constraint tolerance: pull back onto the bound
        xn = xn / over
    return xn, int(stats.get("iter_count", 0)), str(stats.get("return_status", "?"))


def design(a, bound, starts, *, deadline, screen_iter=30, polish_iter=200):
    """IPOPT on the soft-min margin: screen every start, then polish the best two.

    The temperature falls from 0.1 to 0.001 of the spectrum's scale, so that eigenvalues
    about to cross are all pushed before the objective sharpens to the min; a
    sequential-LP polish on the active eigenvalues finishes the best point. Returns
    ``(d, margin, iterations, statuses, timed_out)``.
    """
    k = a.shape[0]
    soft = _SoftMin(a, bound)
    cache = {"objective": _casadi_objective(soft)}
    iters = 0
    statuses = []
    ends = []
    for d0 in starts:
        if time.perf_counter() > deadline:
            break
        x0 = np.concatenate([d0.real, d0.imag])
        xn, it, st = _ipopt_run(cache, soft, a, bound, x0, 0.1, screen_iter, deadline)
        iters += it
        statuses.append(st)
        ends.append((_margin(a, xn[:k] + 1j * xn[k:]), xn))
    ends.sort(key=lambda e: -e[0])
    for _, x in ends[:2]:
        for rel in (0.02, 0.004, 0.001):
            if time.perf_counter() > deadline:
                break
            x, it, st = _ipopt_run(cache, soft, a, bound, x, rel, polish_iter, deadline)
            iters += it
            statuses.append(st)
    timed_out = time.perf_counter() > deadline
    if soft.best_x is None:
        return None, -np.inf, iters, statuses, timed_out
    d = soft.best_x[:k] + 1j * soft.best_x[k:]
    d, margin, steps = slp_polish(a, bound, d, deadline=deadline)
    return d, margin, iters + steps, statuses, timed_out or time.perf_counter() > deadline
