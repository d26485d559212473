"""Regenerate the reference stability reports of the built-in paper scenarios.

Run from the repository root::

    python analysis/reference_reports.py        # reports/paper-five/, reports/paper-six/

Each report is what ``lapform report NAME -o reports/NAME`` writes.
"""

from __future__ import annotations

import sys
from pathlib import Path

from lapform.cli import main


def run() -> int:
    worst = 0
    for name in ("paper-five", "paper-six"):
        code = main(["report", name, "-o", str(Path("reports") / name)])
        worst = max(worst, code)
    return worst


if __name__ == "__main__":
    sys.exit(run())
