"""Shared fixtures and hypothesis strategies: random two-rooted and broken sensing graphs."""

from __future__ import annotations

import os
import signal
from collections import deque

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

settings.register_profile(
    "lapform",
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    # the same examples on every machine and run: CI cannot fail on a draw it never
    # made before (explore with HYPOTHESIS_PROFILE=explore)
    derandomize=True,
)
settings.register_profile("explore", parent=settings.get_profile("lapform"), derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "lapform"))


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


#: Popen keywords for a child a test interrupts with SIGINT: the child starts with the
#: default action, whatever the suite inherited (a background job of a non-interactive
#: shell starts with SIGINT ignored, and Python then never raises KeyboardInterrupt).
INTERRUPTIBLE = {"preexec_fn": _default_sigint}


def two_rooted_edges(rng: np.random.Generator, n: int, extra: int) -> list[tuple[int, int]]:
    """``lapform.random_two_rooted`` as a list of tuples (hashable, for set checks)."""
    from lapform import random_two_rooted

    return [tuple(e) for e in random_two_rooted(n, extra=extra, seed=rng).tolist()]


def relabel(edges, perm):
    return [(int(perm[j]), int(perm[i])) for j, i in edges]


@st.composite
def two_rooted_graphs(draw, max_n: int = 12):
    """(n, edges, roots) with the roots anywhere and cycles among followers."""
    n = draw(st.integers(3, max_n))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    edges = two_rooted_edges(rng, n, extra=int(rng.integers(0, 2 * n)))
    perm = rng.permutation(n)
    return n, relabel(edges, perm), (int(perm[0]), int(perm[1]))


@st.composite
def cut_graphs(draw, max_n: int = 12):
    """(n, edges, roots, hanging, cut): the ``hanging`` nodes hear only ``cut`` and each other."""
    n0 = draw(st.integers(3, max_n))
    h = draw(st.integers(1, 3))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    edges = two_rooted_edges(rng, n0, extra=int(rng.integers(0, n0)))
    cut = int(rng.integers(0, n0))
    hanging = list(range(n0, n0 + h))
    edges.append((cut, hanging[0]))
    for k, v in enumerate(hanging[1:], start=1):
        edges.append((hanging[int(rng.integers(0, k))], v))
        if rng.random() < 0.5:
            edges.append((cut, v))
    for v in hanging:  # cycles inside the hanging group and edges out of it
        if rng.random() < 0.5 and h > 1:
            u = hanging[int(rng.integers(0, h))]
            if u != v:
                edges.append((v, u))
        if rng.random() < 0.5:
            edges.append((v, int(rng.integers(2, n0)) if n0 > 2 else 2))
    return n0 + h, sorted(set(edges)), (0, 1), hanging, cut


@st.composite
def unreachable_graphs(draw, max_n: int = 12):
    """(n, edges, roots, lost): the ``lost`` nodes receive only from each other."""
    n0 = draw(st.integers(3, max_n))
    h = draw(st.integers(1, 3))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    edges = two_rooted_edges(rng, n0, extra=int(rng.integers(0, n0)))
    lost = list(range(n0, n0 + h))
    for k in range(h - 1):
        edges.append((lost[k], lost[k + 1]))
    if h > 1:
        edges.append((lost[-1], lost[0]))
    edges.append((lost[0], 2))  # the lost group may still send
    return n0 + h, sorted(set(edges)), (0, 1), lost


def reachable(n: int, edges, sources, removed=None) -> set[int]:
    """Plain BFS reachability, optionally with one node deleted."""
    adj = [[] for _ in range(n)]
    for j, i in edges:
        adj[j].append(i)
    seen = {s for s in sources if s != removed}
    queue = deque(seen)
    while queue:
        v = queue.popleft()
        for w in adj[v]:
            if w != removed and w not in seen:
                seen.add(w)
                queue.append(w)
    return seen


def brute_force_failing(n: int, edges, roots) -> set[int]:
    """Followers that are not 2-reachable, straight from the definition."""
    followers = set(range(n)) - set(roots)
    bad = followers - reachable(n, edges, roots)
    for u in range(n):
        lost = followers - reachable(n, edges, roots, removed=u) - {u}
        bad |= lost
    return bad


@pytest.fixture
def paper_six():
    from lapform import load_scenario

    return load_scenario("paper-six")


@pytest.fixture
def paper_five():
    from lapform import load_scenario

    return load_scenario("paper-five")


#: A four-robot team that designs, certifies and simulates in about a second (CLI tests).
SQUARE_TEAM = """
name = "square"
[formation]
points = [[0, 0], [1, 0], [1, 1], [0, 1]]
[graph]
position = [[0, 2], [1, 2], [0, 3], [2, 3]]
[gains]
method = "ballantine"
bound = 2.0
[initial]
positions = ["0", "1.5", "2+1j", "-1j"]
[motion]
leader_velocity = "0.2+0.1j"
duration = 30
"""
