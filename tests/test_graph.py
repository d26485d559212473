"""Two-rootedness: known answers, brute force agreement, witnesses and path certificates."""

from __future__ import annotations

import itertools

import networkx as nx
import numpy as np
import pytest
import scipy.sparse as sp
from conftest import (
    brute_force_failing,
    cut_graphs,
    reachable,
    two_rooted_edges,
    two_rooted_graphs,
    unreachable_graphs,
)
from hypothesis import given
from hypothesis import strategies as st

import lapform
from lapform import (
    EdgeList,
    InvalidGraphError,
    NotTwoRootedError,
    _kernels,
    as_edge_list,
    check_two_rooted,
    find_roots,
)


def assert_valid_paths(n, edges, roots, v, paths):
    """Two internally vertex-disjoint root paths to v, every step an edge of the graph."""
    edge_set = set(edges)
    p1, p2 = paths
    assert p1[0] == roots[0] and p2[0] == roots[1]
    assert p1[-1] == v and p2[-1] == v
    for p in (p1, p2):
        assert len(set(p)) == len(p), "a path repeats a node"
        for a, b in itertools.pairwise(p):
            assert (a, b) in edge_set
    assert set(p1[:-1]).isdisjoint(p2[:-1])


def assert_valid_witness(n, edges, roots, result):
    w = result.witness
    assert w.node not in roots
    if w.cut is None:
        assert w.node not in reachable(n, edges, roots)
    else:
        assert w.cut != w.node
        assert w.node in reachable(n, edges, roots)
        assert w.node not in reachable(n, edges, roots, removed=w.cut)


PAPER_SIX = [(1, 2), (3, 2), (2, 3), (4, 3), (0, 4), (3, 4), (5, 4), (1, 5), (4, 5)]
PAPER_FIVE = [(0, 2), (1, 2), (2, 3), (4, 3), (0, 4), (1, 4)]


class TestKnownAnswers:
    @pytest.mark.parametrize("edges,n", [(PAPER_SIX, 6), (PAPER_FIVE, 5)])
    def test_paper_graphs_are_two_rooted(self, edges, n):
        r = check_two_rooted(edges, (0, 1))
        assert r.ok and bool(r) and r.witness is None and r.failing == ()
        for v in range(2, n):
            assert_valid_paths(n, edges, (0, 1), v, r.paths(v))

    def test_paper_six_velocity_graph_fails_from_other_roots(self):
        r = check_two_rooted(PAPER_SIX, (2, 3))
        assert not r
        assert_valid_witness(6, PAPER_SIX, (2, 3), r)

    def test_chain_names_cut(self):
        edges = [(0, 2), (1, 2), (2, 3), (2, 4), (3, 4)]
        r = check_two_rooted(edges, (0, 1))
        assert not r.ok
        assert r.witness == lapform.Witness(3, 2)
        assert r.failing == (3, 4)
        assert r.cut_of(4) == 2
        assert "agent 2 is lost" in r.summary()

    def test_cut_by_a_leader(self):
        r = check_two_rooted([(0, 2), (1, 2), (0, 3)], (0, 1))
        assert r.witness == lapform.Witness(3, 0)
        assert "leader 0" in r.witness.explain(r.roots)

    def test_unreachable_node(self):
        r = check_two_rooted([(0, 2), (1, 2)], (0, 1), n=4)
        assert r.witness == lapform.Witness(3, None)
        assert "cannot be reached" in r.summary()

    def test_paths_of_failing_follower_raise(self):
        r = check_two_rooted([(0, 2), (1, 2), (2, 3)], (0, 1))
        with pytest.raises(NotTwoRootedError, match="agent 3 is cut off when agent 2"):
            r.paths(3)
        with pytest.raises(InvalidGraphError, match="is a root"):
            r.paths(0)

    def test_to_dict_is_json_safe(self):
        import json

        r = check_two_rooted([(0, 2), (1, 2), (2, 3)], (0, 1))
        d = json.loads(json.dumps(r.to_dict()))
        assert d["ok"] is False and d["witness"] == {"node": 3, "cut": 2}
        assert d["failing"] == [{"node": 3, "cut": 2}]


class TestInputForms:
    def test_all_forms_agree(self):
        n = 6
        g = nx.DiGraph(PAPER_SIX)
        arr = np.array(PAPER_SIX)
        mat = np.zeros((n, n), dtype=complex)
        for j, i in PAPER_SIX:
            mat[i, j] = -1 + 1j
        forms = [PAPER_SIX, arr, g, mat, sp.csr_array(mat), as_edge_list(PAPER_SIX)]
        for form in forms:
            e = as_edge_list(form)
            assert e.n == n and sorted(e.pairs()) == sorted(PAPER_SIX)
            assert check_two_rooted(form, (0, 1)).ok

    def test_isolated_nodes_need_n(self):
        assert as_edge_list([(0, 2), (1, 2)]).n == 3
        assert as_edge_list([(0, 2), (1, 2)], n=5).n == 5

    def test_laplacian_object_is_a_graph(self, paper_six):
        lap = lapform.laplacian_from_matrix(paper_six.position_laplacian)
        assert check_two_rooted(lap, (0, 1)).ok

    @pytest.mark.parametrize(
        "graph,kwargs,match",
        [
            ([(0, 0), (1, 2)], {}, "self-loop"),
            ([(-1, 2)], {}, "negative"),
            ([(0, 5)], {"n": 3}, "only 3 agents"),
            ([(0.5, 2)], {}, "integer"),
            ([(0, 1, 2)], {}, "shape"),
            (nx.Graph([(0, 1)]), {}, "undirected"),
            (nx.DiGraph([("a", "b")]), {}, "integers"),
            (nx.DiGraph([(0, 2)]), {}, "missing"),
            ("edges", {}, "cannot read"),
        ],
    )
    def test_bad_graphs(self, graph, kwargs, match):
        with pytest.raises(InvalidGraphError, match=match):
            as_edge_list(graph, **kwargs)

    def test_bad_roots(self):
        with pytest.raises(ValueError, match="must differ"):
            check_two_rooted(PAPER_SIX, (1, 1))
        with pytest.raises(ValueError, match="does not exist"):
            check_two_rooted(PAPER_SIX, (0, 9))


class TestFindRoots:
    def test_prefers_sources(self):
        assert set(find_roots(PAPER_SIX)) == {0, 1}
        r = check_two_rooted(PAPER_SIX)
        assert r.ok and set(r.roots) == {0, 1}

    def test_three_sources_is_impossible(self):
        with pytest.raises(NotTwoRootedError, match="3 groups of agents receive from no one"):
            find_roots([(0, 3), (1, 3), (2, 3)])

    def test_no_sources_strongly_connected(self):
        # a bidirectional ring of 5: any two nodes are valid roots
        edges = [(i, (i + 1) % 5) for i in range(5)] + [((i + 1) % 5, i) for i in range(5)]
        roots = find_roots(edges)
        assert check_two_rooted(edges, roots).ok

    def test_no_pair_exists_returns_failing_result(self):
        # a directed path: every node after the second has a single in-neighbour
        edges = [(0, 1), (1, 2), (2, 3), (3, 4)]
        r = check_two_rooted(edges)
        assert not r.ok
        with pytest.raises(NotTwoRootedError, match="no root pair exists"):
            find_roots(edges)

    @given(two_rooted_graphs(max_n=9))
    def test_finds_a_valid_pair(self, case):
        n, edges, _ = case
        roots = find_roots(edges, n=n)
        assert check_two_rooted(edges, roots, n=n).ok


class TestProperties:
    @given(two_rooted_graphs())
    def test_two_rooted_generator_agrees_with_definition(self, case):
        n, edges, roots = case
        r = check_two_rooted(edges, roots, n=n)
        assert brute_force_failing(n, edges, roots) == set()
        assert r.ok
        for v in set(range(n)) - set(roots):
            assert_valid_paths(n, edges, roots, v, r.paths(v))

    @given(cut_graphs())
    def test_cut_node_is_named(self, case):
        n, edges, roots, hanging, cut = case
        r = check_two_rooted(edges, roots, n=n)
        assert not r.ok
        assert set(r.failing) == set(hanging) == brute_force_failing(n, edges, roots)
        assert r.witness.node == hanging[0] and r.witness.cut == cut
        assert_valid_witness(n, edges, roots, r)

    @given(unreachable_graphs())
    def test_unreachable_node_is_named(self, case):
        n, edges, roots, lost = case
        r = check_two_rooted(edges, roots, n=n)
        assert not r.ok and r.witness.node == lost[0] and r.witness.cut is None
        assert set(r.failing) == set(lost) == brute_force_failing(n, edges, roots)

    @given(st.integers(3, 10), st.integers(0, 2**32 - 1), st.floats(0.05, 0.6))
    def test_random_graphs_agree_with_definition(self, n, seed, density):
        rng = np.random.default_rng(seed)
        mask = rng.random((n, n)) < density
        np.fill_diagonal(mask, False)
        edges = [(int(j), int(i)) for j, i in zip(*np.nonzero(mask), strict=True)]
        roots = tuple(int(v) for v in rng.choice(n, 2, replace=False))
        r = check_two_rooted(edges, roots, n=n)
        expected = brute_force_failing(n, edges, roots)
        assert set(r.failing) == expected
        assert r.ok == (not expected)
        if expected:
            assert_valid_witness(n, edges, roots, r)
        else:
            for v in set(range(n)) - set(roots):
                assert_valid_paths(n, edges, roots, v, r.paths(v))

    @given(st.integers(2, 40), st.integers(0, 2**32 - 1), st.floats(0.02, 0.3))
    def test_dominator_kernel_matches_networkx(self, n, seed, density):
        rng = np.random.default_rng(seed)
        mask = rng.random((n, n)) < density
        np.fill_diagonal(mask, False)
        src, dst = (a.astype(np.int32) for a in np.nonzero(mask))
        out = _kernels.csr(n, src, dst)
        inn = _kernels.csr(n, dst, src)
        idom, _, _ = _kernels.dominators(n, out[0], out[1], inn[0], inn[1], 0)
        g = nx.DiGraph()
        g.add_nodes_from(range(n))
        g.add_edges_from(zip(src.tolist(), dst.tolist(), strict=True))
        expected = nx.immediate_dominators(g, 0)
        for v in range(1, n):
            assert int(idom[v]) == expected.get(v, -1)


def test_large_graph_is_near_linear():
    """10^5 nodes check in well under a second (the kernel is compiled and cached)."""
    import time

    rng = np.random.default_rng(7)
    n = 100_000
    edges = np.array(two_rooted_edges(rng, n, extra=n))
    check_two_rooted([(0, 2), (1, 2)], (0, 1))
    t0 = time.perf_counter()
    r = check_two_rooted(edges, (0, 1), n=n)
    elapsed = time.perf_counter() - t0
    assert r.ok
    assert elapsed < 2.0
    assert_valid_paths(n, [tuple(e) for e in edges.tolist()], (0, 1), n - 1, r.paths(n - 1))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n": 10.0}, "n must be an integer, got 10.0"),
        ({"n": None}, "n must be an integer, got None"),
        ({"n": 10, "extra": -1}, "extra must be >= 0, got -1"),
        ({"n": 10, "extra": 2.5}, "extra must be an integer"),
        ({"n": 10, "seed": -3}, "seed must be a non-negative integer, a numpy.random.Generator"),
        ({"n": 10, "seed": "x"}, r"seed must be .* got 'x' \(a str\)"),
    ],
)
def test_random_two_rooted_names_a_bad_argument(kwargs, message):
    with pytest.raises(lapform.InputError, match=message):
        lapform.random_two_rooted(**kwargs)
    # numpy integers and a Generator are accepted, and an integer seed reproduces
    edges = lapform.random_two_rooted(np.int64(10), extra=np.int32(4), seed=np.int64(3))
    np.testing.assert_array_equal(edges, lapform.random_two_rooted(10, extra=4, seed=3))
    assert lapform.random_two_rooted(10, seed=np.random.default_rng(2)).shape[1] == 2


def test_edge_list_helpers():
    e = EdgeList(4, np.array([0, 1, 2]), np.array([2, 2, 3]))
    assert e.m == 3 and e.in_degree().tolist() == [0, 0, 2, 1]
    assert e.in_neighbours(2) == [0, 1]
    assert e.duplicate_edge() is None
    assert EdgeList(3, np.array([0, 0]), np.array([2, 2])).duplicate_edge() == (0, 2)
    assert sorted(e.to_networkx().edges) == [(0, 2), (1, 2), (2, 3)]


@given(n=st.integers(3, 400), neighbours=st.integers(1, 8), seed=st.integers(0, 2**32 - 1))
def test_random_swarm_is_two_rooted_by_construction(n, neighbours, seed):
    neighbours = min(neighbours, n - 1)
    edges, xi = lapform.random_swarm(n, neighbours=neighbours, seed=seed)
    assert xi.shape == (n,) and np.iscomplexobj(xi)
    assert check_two_rooted(edges, (0, 1))
    assert not np.isin(edges[:, 1], (0, 1)).any() and np.all(edges[:, 0] != edges[:, 1])
    assert len(np.unique(edges, axis=0)) == len(edges)
    # every follower hears at least its nearest robots (duplicates merged)
    indegree = np.bincount(edges[:, 1], minlength=n)[2:]
    assert indegree.min() >= max(2, neighbours)


def test_random_swarm_followers_form_one_large_block_and_leaders_sit_apart():
    edges, xi = lapform.random_swarm(3000, seed=0)
    mat = sp.csr_array((np.ones(len(edges)), (edges[:, 1], edges[:, 0])), shape=(3000, 3000))
    _, _, blocks = lapform.graph.strong_blocks(mat[2:][:, 2:])
    assert max(b.size for b in blocks) >= 0.95 * 2998
    side = np.sqrt(3000)
    assert abs(xi[1] - xi[0]) >= 0.9 * side  # near opposite sides of the square


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n": 2}, "n >= 3"),
        ({"n": 10, "neighbours": 10}, "neighbours must be below n = 10"),
        ({"n": 10, "seed": -1}, "seed must be a non-negative integer"),
    ],
)
def test_random_swarm_names_a_bad_argument(kwargs, message):
    with pytest.raises(lapform.LapformError, match=message):
        lapform.random_swarm(**kwargs)
