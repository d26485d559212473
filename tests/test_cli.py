"""The lapform command, run as a user would (subprocess): output, files and exit codes."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import SQUARE_TEAM

import lapform


def run(*args, cwd=None, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "lapform", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
    )


#: The CLI tests' team, with characters the report must escape in its name.
SQUARE = SQUARE_TEAM.replace('name = "square"', 'name = "square <b>&"', 1)


@pytest.fixture
def square(tmp_path):
    p = tmp_path / "square.toml"
    p.write_text(SQUARE)
    return p


@pytest.fixture(scope="module")
def demo_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "report"
    r = run("demo", "-o", str(out))
    return r, out


def test_demo_writes_the_report(demo_report):
    r, out = demo_report
    assert r.returncode == 0, r.stderr
    text = r.stdout
    assert "two-rooted: yes, from leaders 0 and 1" in text
    assert "follower 4: 0 -> 4   |   1 -> 5 -> 4" in text
    assert "given Laplacian (scenario)" in text and "designed weights (least-norm)" in text
    assert "scenario's D: min Re λ(D_f L_ff) = 1.0571" in text
    assert "PROVEN EXACTLY" in text and "verdict: VERIFIED" in text
    assert f"report: {out / 'report.html'}" in text
    data = json.loads((out / "report.json").read_text())
    assert data["ok"] is True and data["certificate"]["exact_ok"] is True
    assert lapform.recheck(data["certificate"]["exact"]).ok
    assert {p.name for p in (out / "figures").iterdir()} >= {
        "team.png",
        "eigenvalues.png",
        "trajectories.png",
        "formation_error.png",
    }
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 4 and "http" not in html.split("<body>")[1]


def test_demo_navigates_with_the_safety_filter_at_cruise_speed(demo_report):
    r, out = demo_report
    nav = json.loads((out / "report.json").read_text())["navigation"]
    # one run at the scenario's cruise speed, no slower retry
    assert nav["reached"] and nav["safe"] and nav["attempts"] == 1 and nav["speed"] == 1.0
    dep = nav["deployed"]
    # bodies of 0.2 m plus the scenario's 0.1 m clearance, at every sample of the run
    assert dep["safety_distance"] == pytest.approx(0.5)
    assert nav["min_inter_robot_distance"] >= 0.5 * (1 - 1e-9)
    assert dep["min_inter_robot_distance"] >= 0.5 * (1 - 1e-9)
    assert dep["stops"] == [] and 0 < dep["filter_active_fraction"] < 1
    assert nav["min_clearance"] > 0 and nav["final_formation_error"] < 1e-3
    assert (out / "figures" / "navigation_safety.png").is_file()
    assert "safety filter (d_s = 0.5 m)" in r.stdout


def test_report_escapes_scenario_strings(square, tmp_path):
    r = run("report", str(square), "-o", str(tmp_path / "rep"))
    assert r.returncode == 0, r.stderr
    html = (tmp_path / "rep" / "report.html").read_text()
    assert "square &lt;b&gt;&amp;" in html and "square <b>&" not in html


def test_scenarios_lists_builtins():
    r = run("scenarios")
    assert r.returncode == 0 and "paper-five" in r.stdout and "paper-six" in r.stdout


def test_check_json(square):
    r = run("check", str(square), "--json")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert data["ok"] is True and data["two_rooted"]["ok"] is True
    assert data["checks"]["designed exact"]["ok"] is True
    assert data["gains"]["method"] == "ballantine"


def test_design_round_trips(square, tmp_path):
    out = tmp_path / "designed.toml"
    r = run("design", str(square), "-o", str(out))
    assert r.returncode == 0, r.stderr
    s = lapform.load_scenario(out)
    assert s.gains is not None and s.position_laplacian is not None
    lap = lapform.design_weights(lapform.load_scenario(square).position_graph, s.formation)
    np.testing.assert_allclose(s.position_laplacian, lap.dense(), atol=1e-15)
    assert lapform.formation_margin(s.position_laplacian, s.gains) > 0
    assert run("check", str(out)).returncode == 0


def test_design_replaces_unstable_scenario_gains_and_certifies_its_own(tmp_path):
    # a team whose own gains are unstable is what `design` is for: the file it writes
    # holds the new gains, and the certificate it prints is of those, not the old ones
    import importlib.resources

    text = importlib.resources.files("lapform").joinpath("data/paper-six.toml").read_text()
    lines = text.splitlines()
    at = next(i for i, ln in enumerate(lines) if ln.startswith("d = ") or ln.startswith("d="))
    lines[at] = 'd = ["1", "1", "1", "1", "1", "1"]'
    team = tmp_path / "ones.toml"
    team.write_text("\n".join(lines) + "\n")
    assert lapform.formation_margin(lapform.load_scenario(team).position_laplacian, [1] * 6) < 0
    out = tmp_path / "fixed.toml"
    r = run("design", str(team), "-o", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "certificate (the designed gains)" in r.stdout and "(NOT stable)" in r.stdout
    assert "certificate: STABLE" in r.stdout
    s = lapform.load_scenario(out)
    assert lapform.formation_margin(s.position_laplacian, s.gains) > 0
    assert run("check", str(out)).returncode == 0


def test_certify_writes_a_rechecked_certificate(tmp_path):
    out = tmp_path / "cert.json"
    r = run("certify", "paper-five", "--exact", "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert lapform.recheck(out.read_text()).ok


def test_navigate_with_an_ascii_map(tmp_path):
    room = tmp_path / "room.txt"
    # 80 x 50 m at 0.5 m per cell; a wall at x = 38..42 with an 8 m corridor at y = 21..29,
    # too narrow for the 5 m formation (with the grid's own error held back)
    rows = ["." * 160 for _ in range(100)]
    rows = [r[:76] + "#" * 8 + r[84:] if not 42 <= y < 58 else r for y, r in enumerate(rows)]
    room.write_text("\n".join(rows) + "\n")
    r = run(
        "navigate",
        "paper-six",
        "--map",
        str(room),
        "--resolution",
        "0.5",
        "-o",
        str(tmp_path / "nav"),
    )
    assert r.returncode == 0, r.stdout + r.stderr
    nav = json.loads((tmp_path / "nav" / "navigation.json").read_text())
    assert nav["reached"] and nav["safe"] and not nav["collisions"]
    assert nav["smallest_radius_used"] < 5.0
    assert (tmp_path / "nav" / "navigation.gif").read_bytes()[:6] == b"GIF89a"
    bad = run("navigate", "paper-six", "--map", str(tmp_path / "missing.txt"))
    assert bad.returncode == 2 and "map file not found" in bad.stderr


def test_simulate_writes_trajectory(square, tmp_path):
    r = run("simulate", str(square), "-o", str(tmp_path / "sim"))
    assert r.returncode == 0, r.stderr
    traj = json.loads((tmp_path / "sim" / "trajectory.json").read_text())
    assert traj["formation_error"][-1] < 1e-3
    assert (tmp_path / "sim" / "trajectories.png").stat().st_size > 1000


@pytest.mark.parametrize(
    "text,match",
    [
        (None, "file not found"),
        (SQUARE.replace("name =", "name = ="), "not valid TOML"),
        (SQUARE + "\nspeed = 2\n", "unknown key"),
        (SQUARE.replace('"square <b>&"', "3"), "must be a string"),
        (SQUARE.replace("duration = 30", 'duration = "long"'), "must be a number"),
        (SQUARE.replace("[0, 1]]", "[1, 0]]"), "coincide"),
    ],
)
def test_bad_input_exits_2_without_traceback(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    if text is not None:
        p.write_text(text)
    for cmd in (["check", str(p)], ["report", str(p), "-o", str(tmp_path / "out")]):
        r = run(*cmd)
        assert r.returncode == 2, (cmd, r.stdout, r.stderr)
        assert match in r.stderr and "Traceback" not in r.stderr
        assert r.stdout == ""
    assert not (tmp_path / "out").exists()  # nothing written half-way


def test_not_two_rooted_exits_1(square):
    square.write_text(SQUARE.replace("[0, 3], [2, 3]", "[2, 3]"))
    r = run("check", str(square))
    assert r.returncode == 1
    assert "agent 3 is cut off when agent 2 is lost" in r.stdout
    assert "verdict: FAILS VERIFICATION" in r.stdout and "Traceback" not in r.stderr


def test_unstable_gains_exit_1(square):
    square.write_text(SQUARE.replace('method = "ballantine"', 'd = ["1", "1", "-1", "-1"]'))
    r = run("check", str(square), "--no-exact")
    assert r.returncode == 1
    assert "not stable" in r.stdout


def test_help_for_every_command():
    for cmd in (
        [],
        ["demo"],
        ["check"],
        ["design"],
        ["certify"],
        ["simulate"],
        ["report"],
        ["scenarios"],
    ):
        r = run(*cmd, "--help")
        assert r.returncode == 0 and "usage: lapform" in r.stdout


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium is not installed")
def test_report_renders_in_chromium(demo_report, tmp_path):
    """The page loads from disk with no console errors and shows every figure."""
    _, out = demo_report
    flags = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={tmp_path / 'profile'}",
        "--enable-logging=stderr",
        "--v=0",
    ]
    page = (out / "report.html").as_uri()
    # the DOM after load: every <img> decoded (naturalWidth > 0) is marked by a script
    probe = tmp_path / "probe.html"
    probe.write_text(
        (out / "report.html")
        .read_text()
        .replace(
            "</body>",
            "<script>window.addEventListener('load',()=>{const imgs=[...document.images];"
            "document.title='IMAGES '+imgs.length+' OK '+imgs.filter(i=>i.naturalWidth>0)"
            ".length;});</script></body>",
        )
    )
    dom = subprocess.run(
        [CHROMIUM, *flags, "--dump-dom", probe.as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert dom.returncode == 0, dom.stderr[-2000:]
    title = dom.stdout.split("<title>")[1].split("</title>")[0]
    n_img = int(title.split()[1])
    assert n_img >= 4 and title == f"IMAGES {n_img} OK {n_img}"
    console_errors = [ln for ln in dom.stderr.splitlines() if "CONSOLE" in ln and "ERROR" in ln]
    assert not console_errors
    shot = tmp_path / "shot.png"
    r = subprocess.run(
        [CHROMIUM, *flags, "--window-size=1200,3000", f"--screenshot={shot}", page],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0 and shot.stat().st_size > 50_000


def test_region_options_on_design_and_certify(tmp_path):
    # the paper's D2 cannot run a 30 Hz loop (Euler bound 0.023 s): exit 1, reason named
    r = run("certify", "paper-six", "--sample-period", "0.033")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "sample_period: max sample period 0.02295 s" in r.stdout
    # given gains are checked at the period stated (D2 is stable at 0.021 s), and with
    # the design's 10 % robustness only when asked for
    assert run("certify", "paper-six", "--sample-period", "0.021").returncode == 0
    r = run("certify", "paper-six", "--sample-period", "0.021", "--slack", "0.1")
    assert r.returncode == 1 and "0.0231 s (= 0.021 s x (1 + slack 0.1))" in r.stdout
    # a design for it lands inside the region and loads back
    out = tmp_path / "team.toml"
    r = run("design", "paper-six", "-o", str(out), "--sample-period", "0.033", "--delay", "0.05")
    assert r.returncode == 0, r.stdout + r.stderr
    # the certificate printed is the designed loop's, not D2's (0.02295 s)
    assert "certificate (the designed gains)" in r.stdout
    assert "max sample period 0.02295 s" not in r.stdout
    s = lapform.load_scenario(out)
    lim = lapform.deployment_limits(s.position_laplacian, s.gains)
    assert lim.max_sample_period >= 0.033 and lim.delay_margin >= 0.05
    r = run("certify", str(out), "--sample-period", "0.033", "--delay", "0.05")
    assert r.returncode == 0, r.stdout + r.stderr
    r = run("design", "paper-six", "-o", str(out), "--damping", "-1")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "--damping must be positive" in r.stderr
    # values whose products with the spectrum overflow, and a slack past its range
    for option, value, why in (
        ("--delay", "1e308", "--delay must be between 1e-12 and 1e+12, got 1e+308"),
        ("--slack", "1000", "--slack must be a number between 0 and 100, got 1000.0"),
    ):
        r = run("design", "paper-six", "-o", str(tmp_path / "x.toml"), option, value)
        assert r.returncode == 2 and why in r.stderr and "warning" not in r.stderr
        assert not (tmp_path / "x.toml").exists()


def test_certify_exact_proves_the_sampled_and_delayed_loop(square, tmp_path):
    # the square's loops: max sample period 1 s, delay margin π/4 s (both Jordan blocks)
    out = tmp_path / "cert.json"
    r = run(
        "certify",
        str(square),
        "--exact",
        "--sample-period",
        "0.5",
        "--delay",
        "0.5",
        "-o",
        str(out),
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "sampled at h = 1/2 s proven stable" in r.stdout
    data = json.loads(out.read_text())
    assert data["exact"]["sampled"]["period"] == "1/2" and data["exact"]["delay"]["tau"] == "1/2"
    assert lapform.recheck(out.read_text()).ok
    # the command: every claim proven again (0), an altered claim (1), not a certificate (2)
    r = run("recheck", str(out))
    assert r.returncode == 0 and "every claim PROVEN again" in r.stdout, r.stdout + r.stderr
    data["exact"]["sampled"]["period"] = "3/2"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    r = run("recheck", str(bad))
    assert r.returncode == 1 and "FAILED" in r.stdout and "digest mismatch" in r.stdout
    for name, content in (("text.json", "not json"), ("binary.json", b"\xff\xfe\x00")):
        junk = tmp_path / name
        junk.write_bytes(content if isinstance(content, bytes) else content.encode())
        r = run("recheck", str(junk))
        assert r.returncode == 2 and name in r.stderr and "Traceback" not in r.stderr
    r = run("recheck", str(tmp_path / "missing.json"))
    assert r.returncode == 2 and "no such certificate" in r.stderr


def test_certify_exact_fails_beyond_the_sample_period(square):
    # the gains are designed for h = 1.2 s, but H_ff (unit weights, eigenvalue 2) is not
    r = run("certify", str(square), "--exact", "--sample-period", "1.2")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "the exact proof is incomplete: sampled velocity loop at h = 6/5" in r.stdout
    assert "h < 1 s" in r.stdout
    r = run("certify", str(square), "--exact", "--delay", "0")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "--delay must be positive" in r.stderr
