"""Benchmark lapform's graph check and weight design against the tools a user would reach for.

Run from the repository root::

    python analysis/bench_graph.py            # full run (about 1 minute on 2 slow cores)
    python analysis/bench_graph.py --quick    # smaller sizes, sampled naive check
    python analysis/bench_graph.py --seed 7   # other random graphs

Part 1, the two-rooted check. Seeded random graphs with n = 10^3 .. 10^6 nodes and about
3n edges, roots (0, 1), in two families:

  (a) two-rooted by construction: every node i >= 2 receives from two distinct random
      earlier nodes, plus n extra random edges among the followers (cycles);
  (b) uniform random edges (usually not two-rooted).

Self-loops and repeated edges are removed (and resampled, so m is exact). Contenders:

  lapform   ``lapform.check_two_rooted(edges, (0, 1), n=n)`` on an (m, 2) int64 array,
            after one warm-up call on a tiny graph (the numba import and cached-kernel
            load are reported on their own line);
  naive     the definition: delete every node u in turn and breadth-first search from the
            roots with ``scipy.sparse.csgraph.breadth_first_order``, plus one search with
            nothing deleted (n <= 10^4; with --quick a sample of deletions at 10^4, the
            time extrapolated and marked "~");
  networkx  ``networkx.immediate_dominators`` from a super-source joined to both roots
            (n <= 10^5);
  igraph    ``igraph.Graph.dominator(s, mode="out")`` with the same super-source (all n,
            when igraph is installed).

"build" is the time to put the graph into the contender's own structure, "call" the check
itself. Every contender must give the same verdict and the same set of failing followers
as lapform (for the dominator tools a follower fails iff its immediate dominator is not
the super-source; for a sampled naive check, exactly the followers that lapform's
dominator tree says the sampled deletions cut off).

Part 2, weight design, on family (a) graphs with a random generic shape (complex normal
points), n = 50, 200, 1000: ``lapform.design_weights`` (closed form, as a user calls it
and with check=False; both include the two-root check), ``method="socp"`` (one cvxpy
problem) and the baseline of one cvxpy problem per follower (minimise sum_squares(w)
subject to a @ w == 0, sum(w) == 1, Clarabel). At n = 1000 the per-follower baseline
runs on the first 200 followers and is extrapolated ("~"). All weights are compared with
lapform's (max abs difference, required below 1e-6).

Times are wall-clock (time.perf_counter), best of 3 for anything under a second and a
single run otherwise. Ratios are contender time / lapform time. No network is needed.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
import warnings

import _common
import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

import lapform

try:
    import igraph
except ImportError:  # pragma: no cover - optional contender
    igraph = None

ROOTS = (0, 1)
REPEAT_BELOW = 1.0  # seconds: repeat (best of 3) only what runs faster than this
TOL = 1e-6
NAIVE_MAX = 10**4  # largest n for the naive check
NAIVE_SAMPLE = 1000  # deletions sampled when the naive check is not run in full
NX_MAX = 10**5  # largest n for networkx


# ----------------------------------------------------------------------------- helpers


def timed(fn, *, repeats: int = 3):
    """``(best wall time, result of the last run)``; one run only when the first is slow."""
    return _common.timed(fn, repeats=repeats, repeat_below=REPEAT_BELOW)


def fmt_n(n: int) -> str:
    e = round(np.log10(n))
    return f"1e{e}" if 10**e == n else str(n)


def fmt_sci(x: int) -> str:
    """``2999996`` -> ``3e6``."""
    e = len(str(x)) - 1
    mant = x / 10**e
    if round(mant) == 10:
        mant, e = 1.0, e + 1
    return f"{mant:.0f}e{e}"


def fmt_t(t: float | None, approx: bool = False) -> str:
    return _common.fmt_t(t, approx, digits_above_10=2)


def fmt_r(r: float | None, approx: bool = False) -> str:
    return _common.fmt_r(r, approx, digits=2)


table = _common.table


# ------------------------------------------------------------------------ graph makers


def _add_unique_pairs(rng, n: int, low: int, count: int, keys: np.ndarray) -> np.ndarray:
    """``count`` new edges (u, v), u != v, both in [low, n), whose key u*n+v is not in keys."""
    taken = np.sort(keys)
    out = np.zeros((0, 2), dtype=np.int64)
    while out.shape[0] < count:
        need = count - out.shape[0]
        cand = rng.integers(low, n, size=(need + need // 8 + 16, 2), dtype=np.int64)
        cand = cand[cand[:, 0] != cand[:, 1]]
        key = cand[:, 0] * n + cand[:, 1]
        _, first = np.unique(key, return_index=True)
        first.sort()
        cand, key = cand[first], key[first]
        pos = np.searchsorted(taken, key).clip(max=taken.size - 1) if taken.size else None
        fresh = np.ones(key.size, bool) if pos is None else taken[pos] != key
        cand, key = cand[fresh][:need], key[fresh][:need]
        out = np.concatenate([out, cand])
        taken = np.sort(np.concatenate([taken, key]))
    return out


def two_rooted_graph(rng, n: int) -> np.ndarray:
    """Family (a): i >= 2 hears two distinct earlier nodes, plus n follower-follower edges."""
    i = np.arange(2, n, dtype=np.int64)
    j = np.floor(rng.random(n - 2) * i).astype(np.int64)
    k = np.floor(rng.random(n - 2) * (i - 1)).astype(np.int64)
    k += k >= j
    base = np.concatenate([np.column_stack([j, i]), np.column_stack([k, i])])
    extra = _add_unique_pairs(rng, n, 2, n, base[:, 0] * n + base[:, 1])
    edges = np.concatenate([base, extra])
    return edges[rng.permutation(edges.shape[0])]


def uniform_graph(rng, n: int) -> np.ndarray:
    """Family (b): 3n distinct uniform random edges without self-loops."""
    return _add_unique_pairs(rng, n, 0, 3 * n, np.zeros(0, dtype=np.int64))


FAMILIES = {
    "a": ("(a) two-rooted by construction", two_rooted_graph),
    "b": ("(b) uniform random", uniform_graph),
}


def graph_rng(seed: int, family: str, n: int):
    return np.random.default_rng([seed, ord(family), n])


# ------------------------------------------------------------- two-rooted contenders


def super_source_edges(edges: np.ndarray, n: int) -> np.ndarray:
    """The edges plus (s, r1), (s, r2) with super-source s = n."""
    return np.concatenate([edges, np.array([[n, ROOTS[0]], [n, ROOTS[1]]], dtype=np.int64)])


def naive_build(edges: np.ndarray, n: int):
    """CSR on n + 2 nodes: the super-source s = n and a dead-end sink n + 1."""
    ee = super_source_edges(edges, n)
    adj = sp.csr_array((np.ones(ee.shape[0]), (ee[:, 0], ee[:, 1])), shape=(n + 2, n + 2))
    adj.sum_duplicates()
    return adj


def naive_check(adj, n: int, deleted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Followers cut off by deleting one node of ``deleted``, and those never reached.

    Deleting u is done by pointing u's out-edges at the sink for one search (then
    restoring them), so each deletion costs one breadth-first search and O(deg u) edits.
    """
    s, sink = n, n + 1
    ind, ptr = adj.indices, adj.indptr
    follower = np.ones(n, dtype=bool)
    follower[list(ROOTS)] = False

    def unreached() -> np.ndarray:
        order = csgraph.breadth_first_order(adj, s, directed=True, return_predecessors=False)
        seen = np.zeros(n + 2, dtype=bool)
        seen[order] = True
        return ~seen[:n] & follower

    lost = unreached()
    cut = lost.copy()
    for u in deleted.tolist():
        lo, hi = ptr[u], ptr[u + 1]
        saved = ind[lo:hi].copy()
        ind[lo:hi] = sink
        gone = unreached()
        ind[lo:hi] = saved
        gone[u] = False
        cut |= gone
    return np.flatnonzero(cut), np.flatnonzero(lost)


def predicted_cut(res, deleted: np.ndarray) -> np.ndarray:
    """Followers that lapform's dominator tree says ``deleted`` nodes cut off.

    A failing follower v is cut off by deleting u iff u is a dominator of v other than
    the super-source, i.e. u lies on v's chain cut_of(v), cut_of(cut_of(v)), ...
    Unreachable followers (no cut node) are always lost.
    """
    failing = set(res.failing)
    dele = set(deleted.tolist())
    memo: dict[int, bool] = {}

    def hit(v: int) -> bool:
        chain = []
        x = v
        while x not in memo:
            c = res.cut_of(x)
            if c is None:  # unreachable follower
                memo[x] = True
                break
            chain.append(x)
            if c in dele:
                memo[x] = True
                break
            if c not in failing:  # c is a root or a 2-reachable follower: chain ends
                memo[x] = False
                break
            x = c
        val = memo[x]
        for y in chain:
            memo[y] = val
        return val

    return np.array(sorted(v for v in failing if hit(v)), dtype=np.int64)


def nx_build(edges: np.ndarray, n: int):
    import networkx as nx

    g = nx.DiGraph()
    g.add_nodes_from(range(n + 1))
    g.add_edges_from(super_source_edges(edges, n).tolist())
    return g


def nx_check(g, n: int) -> np.ndarray:
    import networkx as nx

    idom = nx.immediate_dominators(g, n)
    bad = [v for v in range(n) if v not in ROOTS and idom.get(v) != n]
    return np.array(bad, dtype=np.int64)


def ig_build(edges: np.ndarray, n: int):
    return igraph.Graph(n=n + 1, edges=super_source_edges(edges, n).tolist(), directed=True)


def ig_failing(dom, n: int) -> np.ndarray:
    d = np.asarray(dom, dtype=float)[:n]  # nan for unreachable nodes
    bad = d != n
    bad[list(ROOTS)] = False
    return np.flatnonzero(bad)


# ----------------------------------------------------------------------------- part 1


def _diff(name: str, mine: np.ndarray, theirs: np.ndarray) -> str:
    return (
        f"only-{name} {np.setdiff1d(mine, theirs)[:10].tolist()}, "
        f"only-lapform {np.setdiff1d(theirs, mine)[:10].tolist()}"
    )


def bench_graph(args, fam: str, n: int, problems: list[str], notes: list[str], *, naive_full: bool):
    """Time every contender on one graph: ``(table rows, m, lapform time)``."""
    title, make = FAMILIES[fam]
    edges = make(graph_rng(args.seed, fam, n), n)
    m = edges.shape[0]
    where = f"family {title}, n={n}, m={m}, seed={args.seed}"

    t_lap, res = timed(lambda: lapform.check_two_rooted(edges, ROOTS, n=n))
    fail = np.array(res.failing, dtype=np.int64)
    unreach = np.array([v for v in fail.tolist() if res.cut_of(v) is None], dtype=np.int64)
    if fam == "a" and not res.ok:
        problems.append(f"lapform says NOT two-rooted on {where}: {res.summary()}")

    head = [fmt_n(n), f"{m:,}", "yes" if res.ok else "no", f"{fail.size:,}", f"{unreach.size:,}"]
    rows = [[*head, "lapform", "-", fmt_t(t_lap), fmt_t(t_lap), "1.00", "1.00", "-"]]
    outdeg = np.bincount(edges[:, 0], minlength=n)
    for r in ROOTS:
        if outdeg[r] == 0:
            other = ROOTS[1] if r == ROOTS[0] else ROOTS[0]
            notes.append(
                f"n={fmt_n(n)}: root {r} has no out-edges in this graph, so every follower "
                f"reached at all is cut off by losing root {other}"
            )

    def row(name, t_build, t_call, agree, approx=False):
        total = t_build + t_call
        return [
            *head,
            name,
            fmt_t(t_build),
            fmt_t(t_call, approx),
            fmt_t(total, approx),
            fmt_r(t_call / t_lap, approx),
            fmt_r(total / t_lap, approx),
            "yes" if agree else "NO",
        ]

    if n <= NAIVE_MAX:
        t_b, adj = timed(lambda: naive_build(edges, n))
        if naive_full:
            deleted = np.arange(n)
        else:
            rng = np.random.default_rng([args.seed, 99, n])
            deleted = np.sort(rng.choice(n, NAIVE_SAMPLE, replace=False))
        t_c, (cut, lost) = timed(lambda: naive_check(adj, n, deleted))
        want = fail if naive_full else predicted_cut(res, deleted)
        agree = np.array_equal(cut, want) and np.array_equal(lost, unreach)
        label = "naive BFS x n" if naive_full else f"naive BFS x {deleted.size}"
        rows.append(row(label, t_b, t_c * n / deleted.size, agree, approx=not naive_full))
        if not agree:
            problems.append(
                f"naive check disagrees with lapform on {where}: naive cut {cut.size} "
                f"followers ({lost.size} unreachable), lapform predicts {want.size} "
                f"({unreach.size}); {_diff('naive', cut, want)}"
            )
        del adj
    if n <= NX_MAX:
        t_b, g = timed(lambda: nx_build(edges, n))
        t_c, bad = timed(lambda: nx_check(g, n))
        agree = np.array_equal(bad, fail)
        rows.append(row("networkx idom", t_b, t_c, agree))
        if not agree:
            problems.append(f"networkx disagrees with lapform on {where}: {_diff('nx', bad, fail)}")
        del g
    if igraph is not None:
        t_b, g = timed(lambda: ig_build(edges, n))
        t_c, dom = timed(lambda: g.dominator(n, mode="out"))
        bad = ig_failing(dom, n)
        agree = np.array_equal(bad, fail)
        rows.append(row("igraph dominator", t_b, t_c, agree))
        if not agree:
            problems.append(
                f"igraph disagrees with lapform on {where}: {_diff('igraph', bad, fail)}"
            )
        del g, dom
    return rows, m, t_lap


def bench_two_rooted(args, problems: list[str]) -> dict:
    """Part 1; returns ``{family: (n, m, lapform time)}`` at the largest size."""
    sizes = [10**3, 10**4] if args.quick else [10**3, 10**4, 10**5, 10**6]
    naive_full_max = 10**3 if args.quick else 10**4

    tiny = np.array([[0, 2], [1, 2], [0, 3], [2, 3]], dtype=np.int64)
    t0 = time.perf_counter()
    lapform.check_two_rooted(tiny, ROOTS, n=4)
    warm = time.perf_counter() - t0
    print(
        f"lapform warm-up: first check_two_rooted on a 4-node graph (numba import + "
        f"cached-kernel load/compile) took {warm:.3f} s; not counted below"
    )
    if igraph is None:
        print("igraph: not importable, skipped")
    print()

    big = {}
    for fam, (title, _) in FAMILIES.items():
        rows, notes = [], []
        for n in sizes:
            r, m, t_lap = bench_graph(args, fam, n, problems, notes, naive_full=n <= naive_full_max)
            rows.extend(r)
            big[fam] = (n, m, t_lap)
        print(f"Two-rooted check, family {title}, roots {ROOTS}, seed {args.seed}")
        print(
            table(
                [
                    "n",
                    "m",
                    "two-rooted",
                    "failing",
                    "unreached",
                    "contender",
                    "build s",
                    "call s",
                    "total s",
                    "call/lap",
                    "total/lap",
                    "agrees",
                ],
                rows,
                left=(2, 5),
            )
        )
        for note in notes:
            print("note:", note)
        print()
    print("unreached = followers no root reaches at all (counted in failing). '~' = extrapolated")
    print("from a random sample of deletions. build = converting the (m, 2) array into the")
    print("contender's graph structure; lapform's call includes that conversion.")
    print()
    return big


# ----------------------------------------------------------------------------- part 2


def per_follower_cvxpy(edges: np.ndarray, xi: np.ndarray, followers: np.ndarray):
    """The user's baseline: one cvxpy least-norm problem per follower (Clarabel)."""
    import cvxpy as cp

    src, dst = edges[:, 0], edges[:, 1]
    order = np.argsort(dst, kind="stable")
    ptr = np.searchsorted(dst[order], np.arange(xi.size + 1))
    w_all = np.full(edges.shape[0], np.nan, dtype=complex)
    for v in followers.tolist():
        sel = order[ptr[v] : ptr[v + 1]]
        a = xi[src[sel]] - xi[v]
        w = cp.Variable(sel.size, complex=True)
        prob = cp.Problem(cp.Minimize(cp.sum_squares(w)), [a @ w == 0, cp.sum(w) == 1])
        prob.solve(solver=cp.CLARABEL)
        if prob.status != cp.OPTIMAL:
            raise RuntimeError(f"per-follower problem for {v} ended {prob.status}")
        w_all[sel] = w.value
    return w_all


def bench_weights(args, problems: list[str]) -> None:
    import cvxpy as cp

    sizes = [50, 200] if args.quick else [50, 200, 1000]
    sample = 200

    t0 = time.perf_counter()
    w = cp.Variable(2, complex=True)
    cp.Problem(cp.Minimize(cp.sum_squares(w)), [cp.sum(w) == 1]).solve(solver=cp.CLARABEL)
    lapform.design_weights([(0, 2), (1, 2)], [0, 1, 1j])
    print(
        f"weight-design warm-up (first cvxpy/Clarabel solve, first design_weights): "
        f"{time.perf_counter() - t0:.3f} s; not counted below"
    )
    print()

    rows, notes = [], []
    for n in sizes:
        rng = np.random.default_rng([args.seed, ord("w"), n])
        edges = two_rooted_graph(rng, n)
        xi = rng.standard_normal(n) + 1j * rng.standard_normal(n)
        m = edges.shape[0]
        followers = np.arange(2, n)

        t_lap, lap = timed(lambda e=edges, x=xi: lapform.design_weights(e, x, leaders=ROOTS))
        ref = lap.values
        t_nock, lap_nc = timed(
            lambda e=edges, x=xi: lapform.design_weights(e, x, leaders=ROOTS, check=False)
        )
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            t_socp, lap_s = timed(
                lambda e=edges, x=xi: lapform.design_weights(e, x, leaders=ROOTS, method="socp")
            )
        for msg in dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught):
            notes.append(f"n={n}: design_weights(method='socp') warned: {msg}")
        run = followers if followers.size <= sample or n <= 200 else followers[:sample]
        approx = run.size < followers.size
        t_pf, w_pf = timed(lambda e=edges, x=xi, r=run: per_follower_cvxpy(e, x, r))
        t_pf *= followers.size / run.size
        done = ~np.isnan(w_pf)

        wmax = float(np.max(np.abs(ref)))
        head = [str(n), f"{m:,}"]
        entries = [
            ("lapform least-norm", t_lap, 0.0, False),
            ("lapform check=False", t_nock, float(np.max(np.abs(lap_nc.values - ref))), False),
            ("lapform socp (1 cvxpy)", t_socp, float(np.max(np.abs(lap_s.values - ref))), False),
            (
                "cvxpy per follower" + (f" ({run.size})" if approx else ""),
                t_pf,
                float(np.max(np.abs(w_pf[done] - ref[done]))),
                approx,
            ),
        ]
        for name, t, diff, ap in entries:
            rows.append(
                [
                    *head,
                    name,
                    fmt_t(t, ap),
                    fmt_r(t / t_lap, ap),
                    fmt_r(t / t_nock, ap),
                    f"{diff:.1e}",
                    f"{wmax:.3g}",
                ]
            )
            if diff > TOL:
                problems.append(
                    f"weights of '{name}' differ from lapform's least-norm by {diff:.2e} at "
                    f"n={n}, seed={args.seed} (max |w| = {wmax:.3g})"
                )
    print(f"Weight design on family (a) graphs, random complex-normal shape, seed {args.seed}")
    print(
        table(
            ["n", "m", "contender", "time s", "/lapform", "/lap nocheck", "max|dw|", "max|w|"],
            rows,
            left=(2,),
        )
    )
    print("lapform least-norm = design_weights(edges, xi) as a user calls it (two-root check,")
    print("closed form, rank verification); check=False skips only the verification; socp is")
    print("verified too. max|dw| = largest |w - w_lapform| over the edges each contender weighed.")
    print("'~': per-follower time extrapolated from the first followers solved.")
    for note in notes:
        print("note:", note)
    print()


# ------------------------------------------------------------------------------- main


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="smaller sizes (about 15 s)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    args = parser.parse_args(argv)

    print(
        f"lapform {lapform.__version__}, numpy {np.__version__}, python "
        f"{platform.python_version()}, {platform.machine()}; "
        f"igraph {getattr(igraph, '__version__', 'absent')}; seed {args.seed}"
        f"{', quick' if args.quick else ''}"
    )
    print(
        f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores "
        f"(other busy processes distort these timings)"
    )
    print()
    t_start = time.perf_counter()
    problems: list[str] = []
    big = bench_two_rooted(args, problems)
    bench_weights(args, problems)

    for fam, (n, m, t) in big.items():
        print(
            f"two-root check, n={fmt_sci(n)}, m={fmt_sci(m)}: {t:.{2 if t >= 0.1 else 4}f} s"
            f" (target < 2 s)"
            f"  [family {FAMILIES[fam][0]}, m = {m:,}]"
        )
    print(
        f"benchmark wall time: {time.perf_counter() - t_start:.1f} s; load average at end "
        f"{os.getloadavg()[0]:.2f}"
    )
    if problems:
        print("\nDISAGREEMENTS:")
        for p in problems:
            print(" -", p)
        return 1
    print("all contenders agree with lapform (verdicts, failing followers, weights within 1e-6)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
