"""Bad input to ``lapform campaign`` and ``lapform recheck``: refused with exit 2.

Spec values a case would refuse later are refused when the spec is read; ``--timeout``
is bounded and refused where it would do nothing; ``recheck`` reads only a regular file
of bounded size and refuses a certificate holding a key twice.

A call that could hang or run a campaign, should the refusal regress, runs in a child
process (its whole process group) killed after ``GUARD`` seconds, so it cannot stall
the suite or start a cluster in the test process.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import lapform
from lapform import certify, design, recheck
from lapform.cli import main
from lapform.exceptions import InputError, ScenarioError

SPEC = "[campaign]\nn = [5]\nseeds = 1\n"
#: lapform._certify.MAX_CERTIFICATE_BYTES (also the cap of ``lapform recheck``)
MAX_CERTIFICATE_BYTES = 64 * 2**20
#: Seconds a child process may take before it counts as hung and is killed.
GUARD = 20.0


def _limit_memory() -> None:  # pragma: no cover - runs in the child
    import resource

    os.setsid()
    resource.setrlimit(resource.RLIMIT_AS, (4 * 2**30, 4 * 2**30))


def run(argv: list[str], *, memory_cap: bool = False) -> tuple[int, str, str]:
    """``argv`` in a new session, killed with its whole group after ``GUARD`` s.

    Returns ``(code, stdout, stderr)``; a child still running at ``GUARD`` fails the
    test. ``memory_cap`` limits its address space to 4 GiB (POSIX only).
    """
    options: dict = {}
    if os.name == "posix":
        if memory_cap:
            options["preexec_fn"] = _limit_memory
        else:
            options["start_new_session"] = True
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **options
    )
    try:
        out, err = proc.communicate(timeout=GUARD)
    except subprocess.TimeoutExpired:
        if os.name == "posix":
            os.killpg(proc.pid, signal.SIGKILL)
        else:
            proc.kill()
        proc.communicate()
        pytest.fail(f"{' '.join(argv[2:])} still running after {GUARD:g} s")
    return proc.returncode, out, err


def cli(*args: str, memory_cap: bool = False) -> tuple[int, str, str]:
    """``lapform ARGS`` in a guarded child process."""
    return run([sys.executable, "-m", "lapform", *args], memory_cap=memory_cap)


def one_error_line(err: str) -> bool:
    return err.startswith("lapform: error: ") and len(err.splitlines()) == 1


@pytest.fixture
def ok_spec(tmp_path: Path) -> Path:
    path = tmp_path / "ok.toml"
    path.write_text(SPEC)
    return path


# ----------------------------------------------------------------- 1. spec ranges


@pytest.mark.parametrize(
    ("text", "key", "message"),
    [
        ("bound = 1e308\n", "campaign.bound", "between 1e-12 and 1e+12, got 1e+308"),
        ("bound = [1, 1e-13]\n", "campaign.bound", "entry 1 must be between 1e-12 and 1e+12"),
        ("delay = 1e308\n", "campaign.delay", "0 (none) or between 1e-12 and 1e+12 s"),
        ("delay = 1e-300\n", "campaign.delay", "0 (none) or between 1e-12 and 1e+12 s"),
        ("sample_period = 1e13\n", "campaign.sample_period", "between 1e-12 and 1e+12 s"),
        ("[gains]\nslack = 1e308\n", "gains.slack", "must be <= 100"),
        (
            "[simulation]\nleader_velocity = [1e300, 0]\n",
            "simulation.leader_velocity",
            "at most 1e+09 m/s in modulus, got 1e+300",
        ),
        (
            "[simulation]\nleader_velocity = '2e9+0j'\n",
            "simulation.leader_velocity",
            "at most 1e+09 m/s",
        ),
        ("[simulation]\nmax_duration = 1e300\n", "simulation.max_duration", "and 1e+12"),
        ("[simulation]\ntime_constants = 1e-300\n", "simulation.time_constants", "1e-12 and"),
        ("[simulation]\ntolerance = 2\n", "simulation.tolerance", "must be <= 1, got 2"),
    ],
)
def test_spec_values_a_case_refuses_are_refused_when_read(tmp_path, text, key, message):
    path = tmp_path / "spec.toml"
    path.write_text(SPEC + text)
    with pytest.raises(ScenarioError) as info:
        lapform.load_campaign(path)
    assert str(info.value).startswith(f"{path}: [{key}] ") and message in str(info.value)


def test_spec_values_at_the_edges_of_the_ranges_are_taken(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text(
        "[campaign]\nn = [5]\nbound = [1e-12, 1e12]\ndelay = [0, 1e-12, 1e12]\n"
        "sample_period = 1e12\n[gains]\nslack = 100\n[simulation]\n"
        "leader_velocity = [6e8, 8e8]\nmax_duration = 1e12\ntime_constants = 1e-12\n"
        "tolerance = 1\n"
    )
    spec = lapform.load_campaign(path)
    assert spec.bounds == (1e-12, 1e12) and spec.delays == (0.0, 1e-12, 1e12)


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("bound = 1e308\n", "campaign.bound"),
        ("delay = 1e308\n", "campaign.delay"),
        ("[simulation]\nleader_velocity = [1e300, 0]\n", "simulation.leader_velocity"),
    ],
)
def test_a_spec_a_case_refuses_is_exit_2_and_writes_nothing(tmp_path, text, key):
    spec = tmp_path / "b.toml"
    spec.write_text(SPEC + text)
    out = tmp_path / "out"
    code, stdout, err = cli("campaign", str(spec), "-o", str(out), "--in-process")
    assert code == 2 and one_error_line(err), err
    assert err.startswith(f"lapform: error: {spec}: [{key}] ")
    assert stdout == "" and not out.exists()


def test_a_spec_with_a_huge_delay_is_exit_2_for_its_case_too(tmp_path, capsys):
    spec = tmp_path / "d.toml"
    spec.write_text(SPEC + "delay = 1e308\n")
    assert main(["campaign", str(spec), "--case", "random-n5-b10-tau1e+308-none-s0"]) == 2
    captured = capsys.readouterr()
    assert one_error_line(captured.err) and f"{spec}: [campaign.delay]" in captured.err
    assert captured.out == ""


# ----------------------------------------------------------------- 2. --timeout bounded


def campaign_with_timeout(spec, out, timeout: str):
    """``lapform campaign SPEC -o OUT`` at an unreachable scheduler with ``--timeout``."""
    return cli(
        "campaign",
        str(spec),
        "-o",
        str(out),
        "--scheduler",
        "tcp://127.0.0.1:1",
        "--timeout",
        timeout,
    )


def test_a_timeout_beyond_a_day_is_exit_2_at_once(ok_spec, tmp_path):
    out = tmp_path / "out"
    code, _, err = campaign_with_timeout(ok_spec, out, "1e308")
    assert code == 2 and one_error_line(err), err
    assert "--timeout must be positive and at most 86400 s (a day), got 1e+308" in err
    assert not out.exists()


def test_the_api_refuses_a_connect_timeout_beyond_a_day(ok_spec, tmp_path):
    out = tmp_path / "out"
    code = (
        "import sys, lapform\n"
        "try:\n"
        f"    lapform.campaign({str(ok_spec)!r}, {str(out)!r}, scheduler='tcp://127.0.0.1:1',"
        " connect_timeout=1e308)\n"
        "except lapform.InputError as err:\n"
        "    print(err)\n"
        "    sys.exit(2)\n"
    )
    status, stdout, err = run([sys.executable, "-c", code])
    assert status == 2, err
    assert stdout.startswith("connect_timeout must be <= 86400, got 1e+308")
    assert not out.exists()


def test_an_unreachable_scheduler_fails_within_the_timeout(ok_spec, tmp_path):
    out = tmp_path / "out"
    t0 = time.monotonic()
    code, _, err = campaign_with_timeout(ok_spec, out, "0.5")
    assert code == 2 and one_error_line(err), err
    assert "cannot reach a Dask scheduler there within 0.5 s" in err
    assert time.monotonic() - t0 < GUARD and not out.exists()


# ----------------------------------------------------------------- 3. --timeout unused


def test_a_timeout_with_case_is_refused(ok_spec, capsys):
    argv = ["campaign", str(ok_spec), "--case", "random-n5-b10-none-s0", "--timeout", "0.001"]
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert one_error_line(captured.err) and "drop --timeout" in captured.err
    assert captured.out == ""


@pytest.mark.parametrize(
    ("where", "message"),
    [
        (["--in-process"], "(--in-process runs the cases here)"),
        (["--workers", "1"], "(a local cluster starts its own workers)"),
        ([], "(a local cluster starts its own workers)"),
    ],
)
def test_a_timeout_without_a_scheduler_is_refused(ok_spec, tmp_path, where, message):
    out = tmp_path / "out"
    code, stdout, err = cli("campaign", str(ok_spec), "-o", str(out), *where, "--timeout", "7")
    assert code == 2 and one_error_line(err), err
    assert "--timeout is the wait for --scheduler" in err and message in err
    assert stdout == "" and not out.exists()


# ----------------------------------------------------------------- 4. recheck's file


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_recheck_refuses_a_fifo_without_waiting(tmp_path):
    fifo = tmp_path / "f.json"
    os.mkfifo(fifo)
    code, _, err = cli("recheck", str(fifo))
    assert code == 2 and one_error_line(err), err
    assert f"{fifo}: not a regular file" in err


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero here")
def test_recheck_refuses_a_device():
    code, _, err = cli("recheck", "/dev/zero", memory_cap=True)
    assert code == 2 and one_error_line(err), err
    assert "/dev/zero: not a regular file" in err


def test_recheck_refuses_a_file_beyond_the_cap(tmp_path, capsys):
    big = tmp_path / "big.json"
    with open(big, "wb") as fh:
        fh.truncate(MAX_CERTIFICATE_BYTES + 1)  # sparse: no disk space
    assert main(["recheck", str(big)]) == 2
    err = capsys.readouterr().err
    assert one_error_line(err)
    assert f"{big}: {MAX_CERTIFICATE_BYTES + 1} bytes, more than the 64 MiB" in err


def test_recheck_refuses_a_folder(tmp_path, capsys):
    assert main(["recheck", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert one_error_line(err) and f"{tmp_path}: is a folder, not a certificate" in err


def test_the_api_refuses_text_beyond_the_cap():
    with pytest.raises(InputError, match="64 MiB a certificate may hold"):
        recheck(" " * (MAX_CERTIFICATE_BYTES + 1))


# ----------------------------------------------------------------- 5. duplicate keys


@pytest.fixture(scope="module")
def six_text() -> str:
    return json.dumps(certify(design("paper-six"), exact=True).to_dict(), indent=1)


def test_a_certificate_with_a_key_twice_is_refused(six_text, tmp_path, capsys):
    assert json.loads(six_text)["stable"] is True
    forged = tmp_path / "forged.json"
    forged.write_text('{"stable": false, ' + six_text[1:], encoding="utf-8")
    assert main(["recheck", str(forged)]) == 2
    captured = capsys.readouterr()
    assert one_error_line(captured.err) and captured.out == ""
    assert f"{forged}: certificate: the key 'stable' appears twice" in captured.err


def test_a_key_twice_inside_the_exact_part_is_refused(six_text):
    text = six_text.replace('"exact": {', '"exact": {"format": "x", ', 1)
    assert text != six_text
    with pytest.raises(InputError, match="the key 'format' appears twice"):
        recheck(text)


def test_the_genuine_certificate_still_rechecks(six_text, tmp_path, capsys):
    path = tmp_path / "cert.json"
    path.write_text(six_text, encoding="utf-8")
    assert main(["recheck", str(path)]) == 0
    assert "every claim PROVEN again" in capsys.readouterr().out
