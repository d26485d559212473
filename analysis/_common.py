"""Helpers shared by the benchmark scripts (text tables, number formats)."""

from __future__ import annotations

import time


def fmt_t(t: float | None, approx: bool = False, *, digits_above_10: int = 2) -> str:
    """Seconds: 4 decimals below 10 s; '~' marks an extrapolated value, '-' a missing one."""
    if t is None:
        return "-"
    s = f"{t:.4f}" if t < 10 else f"{t:.{digits_above_10}f}"
    return ("~" if approx else "") + s


def fmt_r(r: float | None, approx: bool = False, *, digits: int = 2) -> str:
    """A ratio: ``digits`` decimals below 100, whole numbers above."""
    if r is None:
        return "-"
    s = f"{r:.{digits}f}" if r < 100 else f"{r:.0f}"
    return ("~" if approx else "") + s


def table(header: list[str], rows: list[list[str]], left: tuple[int, ...] = ()) -> str:
    """Fixed-width text table; columns in ``left`` are left-aligned, the rest right."""
    widths = [max(len(h), *(len(r[k]) for r in rows)) for k, h in enumerate(header)]

    def line(cells):
        return "  ".join(
            c.ljust(w) if k in left else c.rjust(w)
            for k, (c, w) in enumerate(zip(cells, widths, strict=True))
        ).rstrip()

    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(header), rule, *(line(r) for r in rows)])


def timed(fn, *, repeats: int = 3, repeat_below: float = 1.0):
    """``(best wall time, result of the last run)``; one run only when the first is slow."""
    t0 = time.perf_counter()
    out = fn()
    best = time.perf_counter() - t0
    if best < repeat_below:
        for _ in range(repeats - 1):
            t0 = time.perf_counter()
            out = fn()
            best = min(best, time.perf_counter() - t0)
    return best, out


def speed_probe(k: int = 93, repeats: int = 30) -> float:
    """Median ms of one ``numpy.linalg.eig`` plus the inverse of its eigenvectors of a
    fixed k×k complex matrix on one BLAS thread: the unit of work of the gain design.

    Printed beside wall times so that they can be read against the machine's speed at
    the time (a shared machine's speed varies: the same design took 17.6 s and 30.2 s
    on one machine within an hour, with this probe at 12.6 ms and 21.9 ms).
    """
    import numpy as np
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(0)
    a = rng.standard_normal((k, k)) + 1j * rng.standard_normal((k, k))
    times = []
    with threadpool_limits(1):
        np.linalg.eig(a)
        for _ in range(repeats):
            t0 = time.perf_counter()
            np.linalg.inv(np.linalg.eig(a)[1])
            times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def print_machine(thread_vars=()) -> None:
    """Print the speed probe and, with ``thread_vars``, the BLAS/OpenMP thread settings."""
    import os

    print(
        f"speed probe (eig + inverse of the eigenvectors, 93x93 complex, one thread): "
        f"{speed_probe():.1f} ms at start; wall times scale with it"
    )
    if thread_vars:
        threads = ", ".join(f"{v}={os.environ[v]}" for v in thread_vars)
        print(f"threads: {threads} (the script's default is 1; set them to override)")


def team_sizes(parser, given, sizes, quick_sizes, quick: bool) -> list[int]:
    """The team sizes of a gain benchmark: ``given`` (``--sizes``), else the quick or
    the full default, sorted and unique; a size below 4 is a parser error."""
    out = sorted(set(given or (quick_sizes if quick else sizes)))
    if out[0] < 4:
        parser.error("sizes must be at least 4 (two leaders and two followers)")
    return out
