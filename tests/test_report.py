"""Tests of lapform.report: the deployment numbers in the HTML page and in report.json."""

from __future__ import annotations

import dataclasses
import html
import json
import re

import numpy as np
import pytest

import lapform
from lapform import plotting
from lapform.pipeline import analyse
from lapform.report import _deployment, build_report

LOOP_KEYS = ("delay_margin", "max_sample_period", "damping", "max_modulus")


def _analysis(*, design_gains: bool = True, **region):
    """paper-six (the paper's D2 is the system) with a region; its gain design is short."""
    s = lapform.load_scenario("paper-six")
    s = dataclasses.replace(s, gain_options={**s.gain_options, **region})
    return analyse(
        s, run_simulation=False, run_navigation=False, exact=False, run_gain_design=design_gains
    )


def _read(path):
    return path.read_text(encoding="utf-8"), json.loads(
        (path.parent / "report.json").read_text(encoding="utf-8")
    )


@pytest.fixture(scope="module")
def region_report(tmp_path_factory):
    """paper-six asked for a 50 Hz loop with 10 ms of delay (D2 just keeps to it)."""
    a = _analysis(sample_period=0.02, delay=0.01)
    page, data = _read(build_report(a, tmp_path_factory.mktemp("rep") / "region"))
    return a, page, data


@pytest.fixture(scope="module")
def plain_report(tmp_path_factory):
    a = _analysis(design_gains=False)
    page, data = _read(build_report(a, tmp_path_factory.mktemp("rep") / "plain"))
    return a, page, data


def test_json_deployment_numbers_are_the_certificates(region_report):
    a, _, data = region_report
    cert = a.certificate
    dep = data["deployment"]
    assert dep["delay_margin"] == cert.delay_margin
    assert dep["max_sample_period"] == cert.max_sample_period
    for loop in ("formation", "velocity"):
        for key in LOOP_KEYS:
            assert dep[loop][key] == cert.limits[loop][key], (loop, key)
    # the paper's D2: 0.0115 s and 0.023 s (docs: concepts, deployment limits)
    assert round(dep["formation"]["delay_margin"], 4) == 0.0115
    assert round(dep["formation"]["max_sample_period"], 3) == 0.023
    assert dep["formation"]["damping"] == pytest.approx(8.649, abs=1e-3)
    for key in LOOP_KEYS:
        assert dep["designed"][key] == getattr(a.gains, key)


def test_json_region_verdict_and_transient(region_report):
    a, _, data = region_report
    reg = data["deployment"]["region"]
    # the system certified (D2, the scenario's own) is the one deployed: the pipeline
    # checks it against the region as stated (no slack), and so does the report
    stated = lapform.Region(delay=0.01, sample_period=0.02, slack=0.0)
    assert {k: reg[k] for k in stated.to_dict()} == stated.to_dict()
    assert reg["description"] == stated.describe()
    assert reg["deployed_gains"] == "system" and reg["satisfied"] is True
    assert a.system_gains == "scenario"
    assert a.ok and not stated.violations(lapform.gain_spectrum(a.laplacian, a.system.d))
    # the design, shown beside it, keeps to the region with the design's slack
    region = lapform.Region(delay=0.01, sample_period=0.02)
    assert not region.violations(lapform.gain_spectrum(a.laplacian, a.gains.d))
    for loop in ("formation", "designed", "velocity"):
        assert data["deployment"][loop]["in_region"] is True
        assert data["deployment"][loop]["violations"] == []
    lim = lapform.deployment_limits(a.laplacian, a.system.d)
    assert reg["deployed_limits"]["transient_peak"] == pytest.approx(lim.transient_peak)
    assert reg["deployed_limits"]["transient_path"] == pytest.approx(lim.transient_path)
    assert reg["deployed_limits"]["transient_peak"] >= 1.0


def test_a_transient_not_computed_is_said_so(region_report, monkeypatch):
    # above TRANSIENT_MAX_FOLLOWERS the report keeps the spectral numbers and says why
    # the transient is missing instead of printing empty values
    from lapform.report import _deployment_html

    a, _, _ = region_report
    monkeypatch.setattr(lapform.gains._region, "TRANSIENT_MAX_FOLLOWERS", 3)
    dep = json.loads(json.dumps(_deployment(a, lapform.Region(delay=0.01, sample_period=0.02))))
    lim = dep["region"]["deployed_limits"]
    assert lim["transient_norm"] is None and lim["transient_path"] is None
    assert lim["delay_margin"] == pytest.approx(0.0115, abs=5e-5)
    page = "".join(_deployment_html(dep))
    assert "transient of the deployed gains was not computed" in page
    assert "transient=True" in page and "Transient of the deployed gains: peak" not in page


def test_html_shows_margins_region_and_transient(region_report):
    a, page, data = region_report
    cert = a.certificate
    assert f"<b>{cert.delay_margin:.4g} s</b>" in page
    assert f"<b>{cert.max_sample_period:.4g} s</b>" in page
    assert "<b>0.0115 s</b>" in page and "<b>0.02295 s</b>" in page
    for loop in ("formation", "velocity"):
        lim = cert.limits[loop]
        row = "".join(f"<td >{lim[k]:.4g}</td>" for k in LOOP_KEYS)
        assert row in page, loop
    assert html.escape(lapform.Region(delay=0.01, sample_period=0.02, slack=0).describe()) in page
    assert "in region</th>" in page and ">satisfy it<" in page
    lim = data["deployment"]["region"]["deployed_limits"]
    assert f"<b>{lim['transient_peak']:.4g}</b>" in page
    assert f"<b>{lim['transient_path']:.4g} m</b>" in page
    # team, D2's spectrum and the designed gains' spectrum, each in the region
    assert page.count("data:image/png;base64,") == 3
    captions = re.findall(r"<figcaption>(.*?)</figcaption>", page)
    # D2's with the region as stated, the design's with the region it was designed for
    assert any(
        "shaded: the deployment region (delay 0.01 s, sample period 0.02 s, slack 0)" in c
        for c in captions
    )
    assert any(
        "designed for (delay 0.01 s, sample period 0.02 s, slack 0.1)" in c for c in captions
    )


def test_report_passes_the_region_to_the_eigenvalue_map(region_report, tmp_path, monkeypatch):
    a, _, _ = region_report
    seen = []
    original = plotting.plot_eigenvalues

    def spy(*args, **kwargs):
        seen.append(kwargs.get("region"))
        return original(*args, **kwargs)

    monkeypatch.setattr(plotting, "plot_eigenvalues", spy)
    build_report(a, tmp_path / "rep")
    stated = lapform.Region(delay=0.01, sample_period=0.02, slack=0.0)
    assert seen == [stated, lapform.Region(delay=0.01, sample_period=0.02)]
    assert (tmp_path / "rep" / "figures" / "eigenvalues.png").stat().st_size > 1000


def test_a_region_the_gains_leave_is_reported_escaped(tmp_path):
    # D2 cannot run a 30 Hz loop: its Euler bound is 0.023 s < 0.033 s (given gains are
    # checked at the period stated, without the design's slack)
    a = _analysis(design_gains=False, sample_period=0.033)
    assert not a.ok and a.gains is None
    page, data = _read(build_report(a, tmp_path / "bad"))
    dep = data["deployment"]
    assert dep["region"]["satisfied"] is False and dep["region"]["deployed_gains"] == "system"
    (why,) = dep["formation"]["violations"]
    assert why.startswith("sample_period: max sample period 0.02295 s <= 0.033 s")
    assert dep["formation"]["in_region"] is False and dep["velocity"]["in_region"] is True
    assert html.escape(why) in page and why not in page  # "<" is escaped
    assert ">do NOT satisfy it<" in page


def test_without_region_the_limits_are_still_shown(plain_report):
    # no region and no gain design: the certificate's numbers, no region verdict
    a, page, data = plain_report
    dep = data["deployment"]
    assert dep["region"] is None and dep["designed"] is None
    assert dep["delay_margin"] == a.certificate.delay_margin
    assert dep["max_sample_period"] == a.certificate.max_sample_period
    assert "in_region" not in dep["formation"]
    assert f"<b>{a.certificate.delay_margin:.4g} s</b>" in page
    assert "in region</th>" not in page and "Deployment region" not in page
    assert page.count("data:image/png;base64,") == 2


def test_unstable_numbers_are_json_safe(tmp_path):
    s = lapform.load_scenario("paper-six")
    s = dataclasses.replace(s, gains=np.ones(6, dtype=complex))  # unit gains: unstable
    a = analyse(s, run_simulation=False, run_navigation=False, exact=False, run_gain_design=False)
    assert not a.certificate.stable
    out = build_report(a, tmp_path / "unstable")
    page, data = _read(out)

    def strict(name):
        raise AssertionError(f"report.json holds {name}, which is not JSON")

    json.loads((out.parent / "report.json").read_text(), parse_constant=strict)
    dep = data["deployment"]
    assert dep["stable"] is False
    assert dep["formation"]["damping"] is None and dep["formation"]["delay_margin"] == 0.0
    assert "The system is not stable" in page and "<td >–</td>" in page


def test_the_region_is_judged_on_the_certified_gains_even_when_a_design_ran():
    # `lapform check` designs gains to compare with the scenario's, but certifies the
    # scenario's: a 30 Hz loop that D2 cannot run must fail, whatever the design meets
    a = _analysis(sample_period=0.033)
    assert a.gains is not None and a.system_gains == "scenario"
    assert not a.ok
    bad = [f for f in a.failures if f.startswith("the scenario's gains leave the deployment")]
    assert bad and bad[0].endswith("`lapform design` replaces them with gains designed for it")
    dep = _deployment(a, lapform.Region(sample_period=0.033))
    assert dep["region"]["deployed_gains"] == "system" and dep["region"]["satisfied"] is False
    assert dep["designed"]["max_sample_period"] >= 0.033  # the design would have met it


def test_the_report_says_what_the_gains_keep_on_robots(plain_report, tmp_path):
    # the paper's D2 at lapform's defaults (1 % errors, scalings in [0.1, 1]): the numbers
    # are robust_margin's, and a saturating robot destabilising it is called fragile
    a, page, data = plain_report
    rob = data["robust"]
    r = lapform.robust_margin(a.laplacian, a.system.d, relative_error=0.01, min_scaling=0.1)
    assert rob["worst"] == r.worst and rob["scaled_worst"] == r.scaled_worst
    assert rob["declared"] is False and rob["fragile"] is True
    assert "What survives on robots" in page and "<b>Fragile:</b>" in page
    # declared errors are the scenario's own
    b = _analysis(relative_error=0.02, min_scaling=1.0)
    _, data = _read(build_report(b, tmp_path / "declared"))
    assert data["robust"]["declared"] is True and data["robust"]["relative_error"] == 0.02
    assert data["robust"]["min_scaling"] == 1.0
