"""How much of a designed margin survives errors in the weights or in the gains.

Run from the repository root::

    python analysis/weight_sensitivity.py              # n = 30, 60; graph seeds 0, 1, 2
    python analysis/weight_sensitivity.py --sizes 30 --seeds 0 --draws 20
    python analysis/weight_sensitivity.py --sizes 60 120 --reference   # + 10x-effort runs

Problems: the seeded random teams of ``bench_gains.py`` (two-rooted sensing graph with
cycles among the followers, random generic shape, least-norm weights), bound 10.

For each team the default design (``method="auto"``) and the constructive one
(``method="ballantine"``) are made with the exact weights; with ``--reference`` also the
long-run reference of ``bench_gains.py`` (``method="nlp"`` with 10x the default effort
and starts). Then either every nonzero entry of L_ff ("weights" rows) or every follower
gain d_i ("gains" rows) is multiplied by 1 + ε·z, z a standard complex normal draw
(``--draws`` draws per ε, seeded by the team, the design, ε and the kind of error, so
any subset of the runs reproduces its rows), and the margin min Re λ(D_f L_ff) is
recomputed. The table gives the mean perturbed margin, its relative change (mean and
worst over the draws) and the largest condition number among the five leftmost
eigenvalues of the exact design (‖x‖‖y‖/|yᴴx| from left and right eigenvectors; inf
when one of them is defective to working precision, as where single followers with equal
gains are coupled in a chain): an optimised margin sits where eigenvalues meet, and that
is where they are sensitive. A
study, not a test: it reports numbers and asserts nothing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import scipy.linalg

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_gains

import lapform

EPSILONS = (1e-9, 1e-6, 1e-3)
BOUND = 10.0


#: Condition numbers above 1/eps are reported as inf (defective to working precision).
DEFECTIVE_KAPPA = 1 / np.finfo(float).eps


def leftmost_condition(m: np.ndarray, count: int = 5) -> float:
    """Largest eigenvalue condition number among the ``count`` leftmost of m.

    inf where it exceeds 1/eps: the eigenvalue is defective to working precision (its
    left and right vectors orthogonal), and the quotient only measures rounding.
    """
    w, vl, vr = scipy.linalg.eig(m, left=True, right=True)
    dots = np.abs(np.sum(vl.conj() * vr, axis=0))
    norms = np.linalg.norm(vl, axis=0) * np.linalg.norm(vr, axis=0)
    with np.errstate(divide="ignore"):
        kappa = np.where(dots * DEFECTIVE_KAPPA > norms, norms / dots, np.inf)
    return float(kappa[np.argsort(w.real)[:count]].max())


def perturbed_margins(
    l_ff: np.ndarray, d_f: np.ndarray, eps: float, draws: int, rng, where: str = "weights"
) -> np.ndarray:
    """Margins with every nonzero entry of l_ff (``where="weights"``) or every gain of d_f
    (``where="gains"``) perturbed by a relative eps, the other kept exact."""
    if where not in ("weights", "gains"):
        raise ValueError(f"where must be 'weights' or 'gains', not {where!r}")
    shape = l_ff.shape if where == "weights" else d_f.shape
    mask = l_ff != 0
    out = np.empty(draws)
    for i in range(draws):  # one eigen-decomposition per draw: nothing to vectorise
        z = (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)) / np.sqrt(2)
        if where == "weights":
            out[i] = bench_gains.recomputed_margin(l_ff * (1 + eps * z * mask), d_f)
        else:
            out[i] = bench_gains.recomputed_margin(l_ff, d_f * (1 + eps * z))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[30, 60])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--draws", type=int, default=10)
    parser.add_argument(
        "--reference",
        action="store_true",
        help="also the 10x-effort reference design of bench_gains.py (slow: ~30 s at n = 60)",
    )
    args = parser.parse_args(argv)
    methods = ("auto", "ballantine") + (("reference",) if args.reference else ())
    head = f"{'team':>8} {'design':>10} {'errors':>7} {'margin':>9} {'kappa':>8}"
    head += "".join(f" {f'eps {e:g}: mean (mean / worst)':>32}" for e in EPSILONS)
    print(head)
    for n in args.sizes:
        for seed in args.seeds:
            prob = bench_gains.make_problem(n, seed)
            for j, method in enumerate(methods):
                if method == "reference":
                    g = bench_gains.run_lapform(prob, "reference")[1]
                else:
                    g = lapform.design_gains(prob.lap, method=method, bound=BOUND, seed=0)
                d_f = g.d[prob.followers]
                m = d_f[:, None] * prob.l_ff
                m0 = bench_gains.recomputed_margin(prob.l_ff, d_f)
                kappa = leftmost_condition(m)
                for where in ("weights", "gains"):
                    row = f"{f'{n}/{seed}':>8} {method:>10} {where:>7} {m0:9.4g} {kappa:8.2g}"
                    for i, eps in enumerate(EPSILONS):
                        # each row on its own; the weight rows keep the seeds they had
                        key = [n, seed, j, i] if where == "weights" else [n, seed, j, i, 1]
                        rng = np.random.default_rng(key)
                        got = perturbed_margins(prob.l_ff, d_f, eps, args.draws, rng, where)
                        rel = got / m0 - 1
                        cell = f"{got.mean():.4g} ({rel.mean():+.1%} / {rel.min():+.1%})"
                        row += f" {cell:>32}"
                    print(row, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
