"""Benchmark numeric vs exact stability certification, and python-flint vs sympy.

Run from the repository root::

    python analysis/bench_certify.py           # n = 6, 12, 24, 48
    python analysis/bench_certify.py --quick   # n = 6, 12, 24

On seeded random two-rooted graphs with cycles, an integer-grid shape (so the exact
least-norm weights are rational), Ballantine gains (bound 5) and unit velocity weights,
it times

- ``certify(system)``: python-control poles, ``control.lyap``, DC gain;
- ``certify(system, exact=True)``: the numeric part plus the exact proof (rational L, its
  kernel and rank, Lyapunov certificates for D_f L_ff and H_ff) with python-flint;
- ``recheck(certificate)``: re-verifying the JSON certificate from scratch;
- the baseline a user would reach for to prove the same two definiteness claims exactly:
  sympy's ``Matrix.is_positive_definite`` on the same rational matrices P and
  Q = (M − γI)ᴴP + P(M − γI) (real embeddings), skipped where it would take minutes.

Target: the exact certificate for n = 24 in under 10 s.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import lapform
from lapform import _exact


def system_for(n, seed):
    rng = np.random.default_rng(seed + n)
    edges = lapform.random_two_rooted(n, extra=n, seed=rng)
    while True:
        shape = rng.integers(-20, 21, n) + 1j * rng.integers(-20, 21, n)
        if len(set(shape.tolist())) == n:
            break
    lap = lapform.design_weights(edges, shape)
    gains = lapform.design_gains(lap, method="ballantine", bound=5.0)
    return lapform.FormationSystem(lap, gains, edges)


def best_of(fn, repeats):
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def claim_matrices(cert: dict):
    """The formation claim's exact P and Q = (M − γI)ᴴP + P(M − γI), real embeddings."""
    n = cert["n"]
    lead = cert["leaders"]
    f = [v for v in range(n) if v not in lead]
    src = np.array([e[0] for e in cert["edges"]])
    dst = np.array([e[1] for e in cert["edges"]])
    w = [(_exact.parse(a), _exact.parse(b)) for a, b in cert["weights"]]
    k = len(f)
    lff = _exact.unembed(_exact.follower_block(n, f, src, dst, w))
    d = [(_exact.parse(a), _exact.parse(b)) for a, b in cert["gains"]]
    gamma = _exact.parse(cert["formation_bound"])
    m = [
        [
            (
                d[f[r]][0] * lff[r][c][0] - d[f[r]][1] * lff[r][c][1] - (gamma if r == c else 0),
                d[f[r]][0] * lff[r][c][1] + d[f[r]][1] * lff[r][c][0],
            )
            for c in range(k)
        ]
        for r in range(k)
    ]
    p = [[(_exact.parse(a), _exact.parse(b)) for a, b in row] for row in cert["P_formation"]]
    emb_m, emb_p = _exact.embed(m), _exact.embed(p)
    return emb_p, emb_m.transpose() * emb_p + emb_p * emb_m


def flint_definiteness(mats) -> bool:
    return all(_exact.positive_definite(mat)[0] for mat in mats)


def sympy_definiteness(mats) -> bool:
    import sympy

    out = True
    for mat in mats:
        rows = mat.nrows()
        sym = sympy.Matrix(rows, rows, [sympy.Rational(int(x.p), int(x.q)) for x in mat.entries()])
        out = out and bool(sym.is_positive_definite)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--sympy-max",
        type=int,
        default=12,
        help="largest n for the sympy baseline (n = 24 takes over 10 minutes)",
    )
    args = parser.parse_args(argv)
    sizes = (6, 12, 24) if args.quick else (6, 12, 24, 48)

    lapform.certify(system_for(6, args.seed), exact=True)  # imports and first calls
    print(f"lapform {lapform.__version__}; seed {args.seed}")
    print()
    head = (
        f"{'n':>3}  {'numeric s':>9}  {'exact s':>8}  {'recheck s':>9}  {'exact/num':>9}  "
        f"{'sympy PD s':>10}  {'sympy/flint PD':>14}  {'proven':>6}"
    )
    print(head)
    print("-" * len(head))
    results = {}
    for n in sizes:
        system = system_for(n, args.seed)
        repeats = 3 if n <= 24 else 1
        t_num, _ = best_of(lambda s=system: lapform.certify(s), repeats)
        t_exact, cert = best_of(lambda s=system: lapform.certify(s, exact=True), repeats)
        t_re, rc = best_of(lambda c=cert: lapform.recheck(c.exact), repeats)
        proven = cert.exact_ok and rc.ok
        # the part sympy would replace: the two definiteness tests of the formation claim
        mats = claim_matrices(cert.exact)
        t_flint_pd, ok_flint = best_of(lambda m=mats: flint_definiteness(m), repeats)
        if n <= args.sympy_max:
            t_sym, ok_sym = best_of(lambda m=mats: sympy_definiteness(m), 1)
            if ok_sym != ok_flint:
                raise AssertionError(f"n={n}: sympy and flint disagree on definiteness")
            sym, ratio = f"{t_sym:10.3f}", f"{t_sym / t_flint_pd:14.0f}"
        else:
            sym, ratio = f"{'skipped':>10}", f"{'-':>14}"
        results[n] = t_exact
        print(
            f"{n:>3}  {t_num:9.4f}  {t_exact:8.3f}  {t_re:9.3f}  {t_exact / t_num:9.1f}  "
            f"{sym}  {ratio}  {'yes' if proven else 'NO':>6}"
        )
    print()
    print("exact = numeric certificate + exact proof (python-flint); sympy PD = sympy's")
    print("is_positive_definite on the formation claim's P and Q; sympy/flint PD compares it")
    print("with lapform's fraction-free LU on the same two matrices.")
    t24 = results.get(24)
    if t24 is not None:
        verdict = "PASS" if t24 < 10 else "FAIL"
        print(f"target: exact certificate for n = 24 in under 10 s: {t24:.2f} s  {verdict}")


if __name__ == "__main__":
    main()
