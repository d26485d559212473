"""The documentation in docs/ builds without a single warning, and its examples run.

Warnings are errors (``-W``): a broken cross-reference, a malformed docstring section, a
docstring citing a file outside the project, a public name or a subcommand the pages do
not cover all fail the build, with every problem listed (``--keep-going``).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip(
    "sphinx", reason="Sphinx is not installed; install the test extras: pip install -e '.[test]'"
)

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def doctrees(tmp_path_factory) -> Path:
    """One environment for both builders: the doctest build reuses what html read."""
    return tmp_path_factory.mktemp("doctrees")


def sphinx_build(builder: str, doctrees: Path, out: Path) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", builder]
    command += ["-d", str(doctrees), str(DOCS), str(out)]
    return subprocess.run(
        command,
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )


def test_html_builds_without_warnings(doctrees, tmp_path):
    run = sphinx_build("html", doctrees, tmp_path)
    assert run.returncode == 0, f"sphinx-build -b html failed:\n{run.stderr}{run.stdout}"
    pages = {p.stem for p in tmp_path.glob("*.html")}
    assert {"index", "getting-started", "concepts", "cli", "scenarios", "api"} <= pages
    # the pages speak of the project, not of the machine they were built on
    for page in tmp_path.rglob("*.html"):
        assert str(ROOT) not in page.read_text(encoding="utf-8"), page.name


def test_examples_pass(doctrees, tmp_path):
    run = sphinx_build("doctest", doctrees, tmp_path)
    report = tmp_path / "output.txt"
    details = report.read_text(encoding="utf-8") if report.exists() else ""
    assert run.returncode == 0, f"doctests failed:\n{run.stderr}{details}"
    counts = re.search(r"(\d+) tests\s+(\d+) failures? in tests", details)
    assert counts is not None and int(counts[1]) > 0 and counts[2] == "0", details


def test_schema_page_covers_every_key():
    from lapform.scenario import _SCHEMA

    text = (DOCS / "scenarios.rst").read_text(encoding="utf-8")
    keys = [
        sub for key, spec in _SCHEMA.items() for sub in (spec if isinstance(spec, dict) else [key])
    ]
    missing = [k for k in keys if f"``{k}``" not in text]
    assert not missing, f"docs/scenarios.rst does not describe the scenario keys {missing}"
