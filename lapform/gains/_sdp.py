"""Convex designs of D (cvxpy + Clarabel): the Hermitian-part LMI and Lyapunov iterations.

max γ s.t. Herm(D L_ff) ⪰ γI is a certified lower bound on the margin (often
infeasible); the Lyapunov iteration fixes P from a Lyapunov equation and maximises γ over
D with Herm(P D L_ff) ⪰ γP. Both are LMIs of size 2k in the real embedding; their cost
grows about like k⁶, which is why ``"auto"`` does not run them (see :ref:`concepts-gains`).
The ``"sdp"`` method (:func:`design_block`) runs them from the pivoted construction.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import scipy.linalg

from ..exceptions import InfeasibleError
from ..solver import solve_quietly
from . import _ballantine
from ._problem import AUTO_HINT, BlockProblem, Candidate, Candidates, DesignOptions, Method
from ._spectrum import margin as _margin

__all__: list[str] = []


def sdp_solvers() -> list[str]:
    """The installed cvxpy solvers that take the semidefinite constraints of the steps.

    Read from cvxpy's conic solver table (a solver's supported constraints include a
    PSD cone); where that table is laid out otherwise, every installed solver.
    """
    import cvxpy as cp

    installed = cp.installed_solvers()
    try:
        from cvxpy.reductions.solvers.defines import SOLVER_MAP_CONIC

        return [
            s
            for s in installed
            if s in SOLVER_MAP_CONIC
            and any("PSD" in c.__name__ for c in SOLVER_MAP_CONIC[s].SUPPORTED_CONSTRAINTS)
        ]
    except (ImportError, AttributeError):  # pragma: no cover - another cvxpy layout
        return list(installed)


def check_solver(solver) -> str:
    """``solver`` as cvxpy names it, if it is installed and takes SDPs; else InputError."""
    from .._validation import _given
    from ..exceptions import InputError

    usable = sdp_solvers()
    name = solver.upper() if isinstance(solver, str) else None
    if name not in usable:
        raise InputError(
            f"solver must name an installed cvxpy solver that takes semidefinite "
            f"constraints ({', '.join(usable)}), got {_given(solver)}"
        )
    return name


def _lmi_max_gamma(basis: np.ndarray, q: np.ndarray, bound: float, solver: str):
    """max γ s.t. Herm(Σ d_l B_l) ⪰ γ·Q, |d_l| <= bound, via the real embedding.

    ``basis`` has shape (k, k, k): X(d) = Σ_l d_l basis[l]. Returns (d, γ, status, time).
    """
    import cvxpy as cp

    k = basis.shape[0]
    br = basis.real.reshape(k, -1).T
    bi = basis.imag.reshape(k, -1).T
    a = cp.Variable(k)
    b = cp.Variable(k)
    gamma = cp.Variable()
    xre = cp.reshape(br @ a - bi @ b, (k, k), order="C")
    xim = cp.reshape(bi @ a + br @ b, (k, k), order="C")
    hre = (xre + xre.T) / 2
    him = (xim - xim.T) / 2
    emb = cp.bmat([[hre, -him], [him, hre]])
    qemb = np.block([[q.real, -q.imag], [q.imag, q.real]])
    cons = [
        (emb + emb.T) / 2 - gamma * qemb >> 0,
        cp.SOC(bound * np.ones(k), cp.vstack([a, b]), axis=0),
    ]
    prob = cp.Problem(cp.Maximize(gamma), cons)
    t0 = time.perf_counter()
    try:
        solve_quietly(prob, solver)
    except cp.error.SolverError:
        return None, None, "solver_error", time.perf_counter() - t0
    elapsed = time.perf_counter() - t0
    if a.value is None or prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        return None, None, prob.status, elapsed
    return a.value + 1j * b.value, float(gamma.value), prob.status, elapsed


def _hermitian_certificate(x: np.ndarray, q: np.ndarray) -> float:
    """The largest γ with Herm(X) ⪰ γQ, computed exactly from a generalised eigenproblem."""
    h = (x + x.conj().T) / 2
    return float(scipy.linalg.eigh(h, (q + q.conj().T) / 2, eigvals_only=True)[0])


def design(a, bound, start, *, iterations, deadline, solver) -> Candidate:
    """Hermitian-part SDP, then Lyapunov iterations from the best stabilising point.

    Returns a ``Candidate``: the best point (``start`` when no SDP point beats it), the
    SDP solves (``iterations``), the Hermitian-part SDP's status, the notes and the
    certified lower bound of the best point, where there is one.
    """
    k = a.shape[0]
    basis = np.zeros((k, k, k), dtype=complex)
    basis[np.arange(k), np.arange(k), :] = a  # X(d) = D A: row l of A scaled by d_l
    notes = []
    calls = 0
    status = "optimal"
    d_h, g_h, st_h, _ = _lmi_max_gamma(basis, np.eye(k, dtype=complex), bound, solver)
    calls += 1
    best_d, best_m, best_lb = start, _margin(a, start), None
    if d_h is None:
        notes.append(f"Hermitian-part SDP failed ({st_h}); Lyapunov iteration from the start point")
        status = st_h
    else:
        if st_h != "optimal":
            notes.append(
                f"Hermitian-part SDP ended {st_h}; its point is re-verified from eigenvalues"
            )
        cert = _hermitian_certificate(d_h[:, None] * a, np.eye(k))
        if cert <= 0:
            notes.append(
                f"Hermitian-part relaxation infeasible: no D with |d| <= {bound:g} makes "
                f"Herm(D L_ff) positive definite (best γ = {g_h:.3g})"
            )
        else:
            m_h = _margin(a, d_h)
            if m_h + 1e-9 * max(1.0, abs(m_h)) < cert:
                raise InfeasibleError(
                    f"the SDP certificate γ = {cert:.6g} exceeds the recomputed margin {m_h:.6g}; "
                    f"numerical trouble in the solver, result discarded"
                )
            if m_h > best_m:
                best_d, best_m, best_lb = d_h, m_h, cert
    if best_m <= 0:
        return Candidate(
            best_d, iterations=calls, status=status, notes=tuple(notes), lower_bound=best_lb
        )
    for _ in range(iterations):
        if time.perf_counter() > deadline:
            notes.append("Lyapunov iteration stopped at the time budget")
            break
        m_mat = best_d[:, None] * a - 0.999 * best_m * np.eye(k)
        p = scipy.linalg.solve_continuous_lyapunov(m_mat.conj().T, np.eye(k))
        p = (p + p.conj().T) / 2
        pb = np.einsum("ij,ljk->lik", p, basis)  # P·D·A = Σ d_l P·B_l
        d_new, _, st, _ = _lmi_max_gamma(pb, p, bound, solver)
        calls += 1
        if d_new is None:
            notes.append(f"Lyapunov step ended with status {st}")
            break
        lb = _hermitian_certificate(p @ (d_new[:, None] * a), p)
        m_new = _margin(a, d_new)
        if m_new <= best_m * (1 + 1e-6):
            break
        best_d, best_m = d_new, m_new
        best_lb = lb if lb > 0 and lb <= m_new * (1 + 1e-9) else best_lb
    return Candidate(
        best_d, iterations=calls, status=status, notes=tuple(notes), lower_bound=best_lb
    )


def design_block(problem: BlockProblem, options: DesignOptions) -> Candidates:
    """The ``"sdp"`` method: :func:`design` from the pivoted construction.

    Parameters
    ----------
    problem : BlockProblem
    options : DesignOptions
        ``sdp_iterations`` (the Lyapunov iterations) and ``solver`` (cvxpy's name).

    Returns
    -------
    Candidates
        The constructive candidates (:func:`._ballantine.candidates`, with the
        baselines) and ``"sdp"``, which alone is chosen; the certified lower bound is
        kept only outside a region (scaling into one would void it).
    """
    found = _ballantine.candidates(problem, baselines=True)
    start = found.points.get("ballantine", np.full(problem.k, problem.bound, dtype=complex))
    run = design(
        problem.a,
        problem.bound,
        start,
        iterations=options.sdp_iterations,
        deadline=problem.deadline,
        solver=options.solver,
    )
    found = found.add(
        problem,
        "sdp",
        run,
        status=run.status,
        lower_bound=run.lower_bound if problem.region.active is False else None,
        solvers={"sdp": options.solver},
        hint=AUTO_HINT,
    )
    return replace(found, pool=tuple(c for c in ("sdp",) if c in found.points))


#: The ``"sdp"`` method reads the Lyapunov iterations and the solver, which must be an
#: installed cvxpy solver that takes semidefinite constraints.
METHOD = Method(
    "sdp",
    design_block,
    options=("sdp_iterations", "solver"),
    checks=(("solver", check_solver),),
)
