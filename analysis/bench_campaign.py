"""Benchmark lapform.campaign: one process vs the local Dask cluster vs a hand-started one.

Run from the repository root::

    python analysis/bench_campaign.py            # 48 cases: n = 8, 12, 16, 24, 6 seeds
    python analysis/bench_campaign.py --quick    # 16 cases: n = 8, 12, 4 seeds
    python analysis/bench_campaign.py --teams 200  # also the 200-case summary campaign

The campaign: the ``random`` family (two-rooted, with follower cycles), gain bound 10,
faults ``none`` and ``link``, the spec's default small budgets (2 random NLP starts,
effort 400). The same campaign runs, each time into a fresh folder:

- ``in-process``: one case after another in this process, without Dask (this process
  has run one case first, so its imports are paid before the clock starts);
- ``local cluster, 1 worker``: ``lapform.campaign(..., workers=1)``;
- ``local cluster, all cores``: ``workers=None``, one single-threaded worker process
  per core;
- ``scheduler (by hand)``: ``dask scheduler`` and ``dask worker --nworkers 2
  --nthreads 1`` started as subprocesses on 127.0.0.1, then ``lapform campaign SPEC -o
  DIR --scheduler ADDRESS`` as a user would run it.

Reported per run: wall time of the campaign call (cluster start or connection, the
workers' first imports and the summary included), cases per second over that time, the
ratio to the in-process rate, and whether its results.csv is byte-identical to the
in-process one. The cluster runs pay a fixed start-up of a few seconds (worker
processes, their imports), so their ratio grows with the campaign's length; on a
machine shared with other work the per-core speed-up is below the core count.

``--teams N`` also runs an N-case campaign (sizes 8, 12, 16, 24 x N/8 seeds x faults
none and link) on the local cluster into ``reports/campaign-N/`` and prints its summary.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import fmt_r, fmt_t, table

import lapform

ROOT = Path(__file__).resolve().parent.parent


def spec_text(sizes, seeds, name="bench") -> str:
    return (
        "[campaign]\n"
        f'name = "{name}"\n'
        'family = ["random"]\n'
        f"n = {list(sizes)}\n"
        f"seeds = {seeds}\n"
        "bound = 10.0\n"
        'faults = ["none", "link"]\n'
    )


def hand_started_scheduler(folder: Path, workers: int):
    """``dask scheduler`` and ``dask worker`` subprocesses; their address and processes."""
    info = folder / "scheduler.json"
    scheduler_cmd = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    scheduler_cmd += ["--host", "127.0.0.1", "--port", "0", "--no-dashboard"]
    scheduler_cmd += ["--scheduler-file", str(info), "--idle-timeout", "600"]
    scheduler = subprocess.Popen(
        scheduler_cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.monotonic() + 60
    while not info.is_file() and time.monotonic() < deadline:
        time.sleep(0.1)
    address = json.loads(info.read_text())["address"]
    worker_cmd = [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file"]
    worker_cmd += [str(info), "--nworkers", str(workers), "--nthreads", "1"]
    worker_cmd += ["--death-timeout", "60", "--no-dashboard"]
    worker = subprocess.Popen(worker_cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return address, [worker, scheduler]


def stop(procs) -> None:
    for proc in procs:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class Clock:
    """A progress callback that notes when each case finished."""

    def __init__(self):
        self.times = []

    def __call__(self, done, total, row):
        self.times.append(time.perf_counter())

    def steady(self) -> float | None:
        """Cases per second from the first finished case to the last."""
        t = self.times
        return (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else None


def timed_run(label, spec, out, **where):
    clock = Clock()
    res = lapform.campaign(spec, out, progress=clock, **where)
    print(f"  {label}: {res.wall_time:.1f} s", file=sys.stderr)
    return {
        "label": label,
        "workers": res.workers,
        "wall": res.wall_time,
        "steady": clock.steady(),
        "out": out,
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--teams", type=int, default=0, help="also an N-case summary campaign")
    args = parser.parse_args(argv)
    sizes, seeds = ((8, 12), 4) if args.quick else ((8, 12, 16, 24), 6)
    box = Path(tempfile.mkdtemp(prefix="bench-campaign-"))
    try:
        spec_path = box / "bench.toml"
        spec_path.write_text(spec_text(sizes, seeds))
        spec = lapform.load_campaign(spec_path)
        total = len(spec.cases())
        cores = lapform._campaign._cores()
        print(
            f"lapform {lapform.__version__}; {total} cases (random family, n = "
            f"{', '.join(map(str, sizes))}, {seeds} seeds, faults none and link); {cores} cores"
        )
        print()
        spec.run_case(spec.cases()[0].id)  # this process's imports, before any clock

        runs = [
            timed_run("in-process", spec, box / "in-process", in_process=True),
            timed_run("local cluster, 1 worker", spec, box / "one", workers=1),
            timed_run("local cluster, all cores", spec, box / "all"),
        ]
        address, procs = hand_started_scheduler(box, workers=2)
        try:
            runs.append(
                timed_run("scheduler by hand, 2 workers", spec, box / "sched", scheduler=address)
            )
            # the command line's --scheduler path, on the same cluster (warm workers now)
            cmd = [sys.executable, "-m", "lapform", "campaign", str(spec_path)]
            cmd += ["-o", str(box / "cli"), "--scheduler", address, "--timeout", "60", "--json"]
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
            if r.returncode != 0:
                raise SystemExit(f"lapform campaign --scheduler failed:\n{r.stderr}")
            data = json.loads(r.stdout)
            runs.append(
                {
                    "label": "lapform campaign --scheduler (warm)",
                    "workers": data["workers"],
                    "wall": data["wall_time"],
                    "steady": None,
                    "out": box / "cli",
                }
            )
        finally:
            stop(procs)

        reference = (box / "in-process" / "results.csv").read_bytes()
        base = runs[0]
        rows = []
        for run in runs:
            rate = total / run["wall"]
            steady = run["steady"]
            same = (run["out"] / "results.csv").read_bytes() == reference
            rows.append(
                [
                    run["label"],
                    str(run["workers"]),
                    fmt_t(run["wall"]),
                    f"{rate:.2f}",
                    fmt_r(rate / (total / base["wall"])),
                    "-" if steady is None else f"{steady:.2f}",
                    "-" if steady is None else fmt_r(steady / base["steady"]),
                    "yes" if same else "NO",
                ]
            )
        head = [
            "run",
            "workers",
            "wall (s)",
            "cases/s",
            "ratio",
            "steady cases/s",
            "ratio",
            "same table",
        ]
        print(table(head, rows, left=(0,)))
        print()
        print("wall = the campaign call: cluster start or connection, the workers' first")
        print("imports, every case, the table rewrite and the summary page; steady = from the")
        print("first finished case to the last. Ratios are to the in-process run.")

        if args.teams:
            per = max(1, args.teams // (4 * 2))
            big = ROOT / "reports" / f"campaign-{args.teams}"
            big_spec = box / "big.toml"
            big_spec.write_text(spec_text((8, 12, 16, 24), per, name=f"{args.teams} random teams"))
            shutil.rmtree(big, ignore_errors=True)
            res = lapform.campaign(big_spec, big, progress=True)
            print()
            print(res.summary())
            print(f"\nsummary: {res.summary_html.relative_to(ROOT)}")
    finally:
        shutil.rmtree(box, ignore_errors=True)


if __name__ == "__main__":
    main()
