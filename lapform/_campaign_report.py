"""The summary of a campaign: numbers per group, ``summary.json`` and ``summary.html``.

The page follows the stability report's style (:mod:`lapform.report`): one self-contained
HTML file, figures drawn with the matplotlib Figure API (no pyplot, no global state) and
embedded as base64 PNG, every string from the spec HTML-escaped.
"""

from __future__ import annotations

import base64
import io
import json
import math
from collections import Counter
from itertools import pairwise

__all__: list[str] = []

#: How a summary page starts: the campaign refuses a summary.html that does not.
PAGE_START = "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"

#: Colours of the faults in every figure, and of the failure causes.
_FAULT_COLOURS = {"none": "#1f77b4", "link": "#ff7f0e", "robot": "#2ca02c"}
_CAUSE_COLOURS = {
    "not two-rooted": "#d62728",
    "weights": "#9467bd",
    "velocity graph": "#8c564b",
    "gains": "#e377c2",
    "unstable": "#7f7f7f",
    "region": "#bcbd22",
    "no convergence": "#17becf",
    "time budget": "#ffbb78",
    "error": "#000000",
}


def _median(values: list[float]) -> float | None:
    v = sorted(values)
    if not v:
        return None
    k = len(v) // 2
    return v[k] if len(v) % 2 else 0.5 * (v[k - 1] + v[k])


def _quantile(values: list[float], q: float) -> float | None:
    v = sorted(values)
    if not v:
        return None
    pos = q * (len(v) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(v) - 1)
    return v[lo] + (pos - lo) * (v[hi] - v[lo])


def groups(rows: list[dict]) -> list[dict]:
    """Per (family, fault, n), in the order the rows first show them."""
    order: dict[tuple, list[dict]] = {}
    for r in rows:
        order.setdefault((r["family"], r["fault"], r["n"]), []).append(r)
    out = []
    for (family, fault, n), members in order.items():
        margins = [r["margin"] for r in members if r["stable"] and r["margin"] is not None]
        causes = Counter(r["cause"] for r in members if not r["ok"])
        out.append(
            {
                "family": family,
                "fault": fault,
                "n": n,
                "cases": len(members),
                "two_rooted": sum(1 for r in members if r["two_rooted"]),
                "stable": sum(1 for r in members if r["stable"]),
                "ok": sum(1 for r in members if r["ok"]),
                "errors": causes.get("error", 0),
                "success_rate": sum(1 for r in members if r["ok"]) / len(members),
                "margin_median": _median(margins),
                "margin_q25": _quantile(margins, 0.25),
                "margin_q75": _quantile(margins, 0.75),
                "margin_min": min(margins, default=None),
                "causes": dict(sorted(causes.items())),
            }
        )
    return out


def _g(value, digits: int = 4) -> str:
    return "–" if value is None else f"{value:.{digits}g}"


def _how(result) -> str:
    """Where the cases ran: ``local cluster, 2 workers``."""
    return f"{result.where}, {result.workers} worker{'s' if result.workers != 1 else ''}"


def text_summary(result) -> str:
    rows = result.rows
    spec = result.spec
    causes = Counter(r["cause"] for r in rows if not r["ok"])
    rate = result.ran / result.wall_time if result.wall_time > 0 else 0.0
    lines = [
        f"campaign {spec.name}: {len(rows)} cases ({result.ran} run now, {result.resumed} "
        f"already in the table) in {result.wall_time:.1f} s"
        + (f", {rate:.2f} cases/s ({_how(result)})" if result.ran else ""),
        f"  two-rooted {sum(1 for r in rows if r['two_rooted'])}, stable "
        f"{sum(1 for r in rows if r['stable'])}, passed every check {result.ok} of {len(rows)}",
        "",
        f"  {'family':8s} {'fault':6s} {'n':>5s} {'cases':>6s} {'2-rooted':>9s} "
        f"{'stable':>7s} {'ok':>5s} {'margin (median)':>16s}",
    ]
    for g in groups(rows):
        lines.append(
            f"  {g['family']:8s} {g['fault']:6s} {g['n']:5d} {g['cases']:6d} "
            f"{g['two_rooted']:9d} {g['stable']:7d} {g['ok']:5d} {_g(g['margin_median']):>16s}"
        )
    if causes:
        lines += ["", "failure causes: " + ", ".join(f"{k} {v}" for k, v in sorted(causes.items()))]
    for r in result.errors[:5]:
        lines.append(f"  error in {r['case']}: {r['error']}")
    if len(result.errors) > 5:
        lines.append(f"  ... {len(result.errors) - 5} more errors in the table")
    return "\n".join(lines)


def summary_dict(result) -> dict:
    rows = result.rows
    spec = result.spec
    return {
        "name": spec.name,
        "description": spec.description,
        "source": spec.source,
        "fingerprint": spec.fingerprint,
        "grid": _grid_hash(rows),
        "table": _rows_hash(rows),
        "settings": spec.settings(),
        "axes": {
            "family": list(spec.families),
            "n": list(spec.sizes),
            "seeds": len(spec.seeds),
            "bound": list(spec.bounds),
            "delay": list(spec.delays),
            "sample_period": list(spec.sample_periods),
            "faults": list(spec.faults),
        },
        "cases": len(rows),
        "ran": result.ran,
        "resumed": result.resumed,
        "wall_time": result.wall_time,
        "where": result.where,
        "workers": result.workers,
        "two_rooted": sum(1 for r in rows if r["two_rooted"]),
        "stable": sum(1 for r in rows if r["stable"]),
        "ok": result.ok,
        "errors": len(result.errors),
        "causes": dict(sorted(Counter(r["cause"] for r in rows if not r["ok"]).items())),
        "groups": groups(rows),
    }


# --------------------------------------------------------------------------- figures


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


def _spacing(rows: list[dict]) -> float:
    """The smallest gap between the team sizes (1 for a single size)."""
    ns = sorted({r["n"] for r in rows})
    return float(min((b - a for a, b in pairwise(ns)), default=1))


def _per_family_axes(families, height=3.2):
    from matplotlib.figure import Figure

    k = len(families)
    fig = Figure(figsize=(min(4.2 * k, 13.0), height), layout="constrained")
    axes = fig.subplots(1, k, squeeze=False)[0]
    return fig, axes


def _success_figure(gs: list[dict], families, faults) -> bytes:
    fig, axes = _per_family_axes(families)
    for ax, family in zip(axes, families, strict=True):
        for fault in faults:
            pts = sorted((g["n"], g) for g in gs if g["family"] == family and g["fault"] == fault)
            if not pts:
                continue
            ns = [p[0] for p in pts]
            colour = _FAULT_COLOURS.get(fault, "#444444")
            passed = [100 * g["success_rate"] for _, g in pts]
            rooted = [100 * g["two_rooted"] / g["cases"] for _, g in pts]
            ax.plot(ns, passed, "o-", color=colour, label=f"{fault}: passed")
            ax.plot(ns, rooted, "s--", color=colour, alpha=0.6, ms=4, label=f"{fault}: two-rooted")
        ax.set_xticks(sorted({g["n"] for g in gs}))
        ax.set_title(family)
        ax.set_xlabel("team size n")
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("cases (%)")
    axes[0].legend(fontsize=7, loc="lower left")
    return _png(fig)


def _margin_figure(rows: list[dict], gs: list[dict], families, faults) -> bytes:
    fig, axes = _per_family_axes(families)
    # each fault's dots beside the others at each n, a fifth of the gap between sizes apart
    gap = _spacing(rows)
    offsets = {f: (k - (len(faults) - 1) / 2) * 0.2 * gap for k, f in enumerate(faults)}
    for ax, family in zip(axes, families, strict=True):
        for fault in faults:
            colour = _FAULT_COLOURS.get(fault, "#444444")
            pts = [
                (r["n"], r["margin"])
                for r in rows
                if r["family"] == family and r["fault"] == fault and r["stable"]
            ]
            if pts:
                xs = [p[0] + offsets[fault] for p in pts]
                ys = [p[1] for p in pts]
                ax.scatter(xs, ys, s=9, color=colour, alpha=0.35, linewidths=0)
            med = sorted(
                (g["n"], g["margin_median"], g["margin_q25"], g["margin_q75"])
                for g in gs
                if g["family"] == family and g["fault"] == fault and g["margin_median"] is not None
            )
            if med:
                ns = [m[0] for m in med]
                ax.plot(ns, [m[1] for m in med], "o-", color=colour, label=f"{fault} (median)")
                lo, hi = [m[2] for m in med], [m[3] for m in med]
                ax.fill_between(ns, lo, hi, color=colour, alpha=0.15)
        ax.set_xticks(sorted({r["n"] for r in rows}))
        ax.set_title(family)
        ax.set_xlabel("team size n")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("margin min Re λ(D_f L_ff)")
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=7, loc="best")
    return _png(fig)


def _causes_figure(gs: list[dict], families, faults) -> bytes:
    from matplotlib.figure import Figure

    labels, counts = [], []
    for family in families:
        for fault in faults:
            members = [g for g in gs if g["family"] == family and g["fault"] == fault]
            if not members:
                continue
            total = Counter()
            for g in members:
                total.update(g["causes"])
            total["passed"] = sum(g["ok"] for g in members)
            labels.append(f"{family} / {fault}")
            counts.append(total)
    kinds = ["passed", *[c for c in _CAUSE_COLOURS if any(c in t for t in counts)]]
    fig = Figure(figsize=(8.0, 0.4 * len(labels) + 1.6), layout="constrained")
    ax = fig.add_subplot()
    left = [0] * len(labels)
    for kind in kinds:
        widths = [t.get(kind, 0) for t in counts]
        colour = "#11772d" if kind == "passed" else _CAUSE_COLOURS[kind]
        ax.barh(labels, widths, left=left, color=colour, label=kind)
        left = [a + b for a, b in zip(left, widths, strict=True)]
    ax.invert_yaxis()
    ax.set_xlabel("cases")
    ax.grid(axis="x", alpha=0.3)
    fig.legend(fontsize=7, loc="outside lower center", ncol=min(5, len(kinds)))
    return _png(fig)


# --------------------------------------------------------------------------- the page


def _figure(data: bytes, caption: str) -> str:
    from .report import _e

    b64 = base64.b64encode(data).decode("ascii")
    return (
        f'<figure><img alt="{_e(caption)}" src="data:image/png;base64,{b64}">'
        f"<figcaption>{_e(caption)}</figcaption></figure>"
    )


def summary_html(result) -> str:
    from .report import _CSS, _e, _table

    rows = result.rows
    spec = result.spec
    gs = groups(rows)
    families = [f for f in spec.families if any(r["family"] == f for r in rows)]
    faults = [f for f in spec.faults if any(r["fault"] == f for r in rows)]
    data = summary_dict(result)
    clean = not result.errors
    out = [
        PAGE_START,
        _marker(result),
        f"<title>lapform campaign: {_e(spec.name)}</title><style>{_CSS}</style></head><body>",
        f"<h1>Campaign: {_e(spec.name)}</h1>",
        f"<p>{_e(spec.description)}</p>" if spec.description else "",
        f"<p class='verdict {'ok' if clean else 'bad'}'>{result.ok} of {len(rows)} cases "
        f"passed every check, {len(result.errors)} raised an error</p>",
        f"<p>{len(rows)} cases: {data['two_rooted']} two-rooted, {data['stable']} stable, "
        f"{data['errors']} errors. {result.ran} ran in this run and {result.resumed} were "
        f"already in the table; {result.wall_time:.1f} s"
        + (f" ({_e(_how(result))})" if result.ran else "")
        + ".</p>",
    ]
    if rows:
        out.append("<h2>Success rate</h2>")
        out.append(
            _figure(
                _success_figure(gs, families, faults),
                "Cases that pass every check (solid) and that are two-rooted (dashed) against "
                "the team size, per family and fault",
            )
        )
        out.append("<h2>Margin</h2>")
        out.append(
            _figure(
                _margin_figure(rows, gs, families, faults),
                "The designed margin min Re λ(D_f L_ff) of every stable case (dots), its median "
                "and interquartile band, against the team size",
            )
        )
        out.append("<h2>Failure causes</h2>")
        out.append(
            _figure(
                _causes_figure(gs, families, faults),
                "Per family and fault: the cases that passed, and the first check each other "
                "case failed",
            )
        )
    out.append("<h2>Per group</h2>")
    head = [
        "family",
        "fault",
        "n",
        "cases",
        "two-rooted",
        "stable",
        "passed",
        "margin median",
        "margin q25–q75",
        "failure causes",
    ]
    body = [
        [
            _e(g["family"]),
            _e(g["fault"]),
            str(g["n"]),
            str(g["cases"]),
            str(g["two_rooted"]),
            str(g["stable"]),
            str(g["ok"]),
            _g(g["margin_median"]),
            f"{_g(g['margin_q25'])} – {_g(g['margin_q75'])}",
            _e(", ".join(f"{k} {v}" for k, v in g["causes"].items()) or "–"),
        ]
        for g in gs
    ]
    out.append(_table(head, body, left=(0, 1, 9)))
    errors = result.errors
    if errors:
        out.append("<h2>Errors</h2>")
        out.append(
            f"<p>{len(errors)} cases raised; each is rerun alone with "
            f"<code>lapform campaign SPEC --case ID</code>.</p>"
        )
        out.append(
            _table(
                ["case", "error"],
                [[_e(r["case"]), _e(r["error"])] for r in errors[:100]],
                left=(0, 1),
            )
        )
    failing = [r for r in rows if not r["ok"] and r["cause"] != "error"]
    if failing:
        out.append("<h2>Failed checks (first 50)</h2>")
        out.append(
            _table(
                ["case", "cause", "reason"],
                [[_e(r["case"]), _e(r["cause"]), _e(r["reason"] or "")] for r in failing[:50]],
                left=(0, 1, 2),
            )
        )
    out.append("<h2>Settings</h2>")
    settings = spec.settings()
    out.append(
        _table(
            ["setting", "value"],
            [["seed", str(settings["seed"])]]
            + [[f"gains.{k}", _e(v)] for k, v in settings["gains"].items()]
            + [[f"simulation.{k}", _e(v)] for k, v in settings["simulation"].items()],
            left=(0, 1),
        )
    )
    out.append("<h2>Versions</h2>")
    out.append(
        _table(
            ["package", "version"], [[_e(k), _e(v)] for k, v in _versions().items()], left=(0, 1)
        )
    )
    out.append("</body></html>")
    return "\n".join(out)


def _versions() -> dict[str, str]:
    """The report's package versions, and Dask's."""
    from importlib import metadata

    from .report import versions

    out = versions()
    for name in ("dask", "distributed"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _grid_hash(rows: list[dict]) -> str:
    """A hash of the case ids, in order: which grid a summary describes."""
    import hashlib

    text = "\n".join(r["case"] for r in rows)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def _rows_hash(rows: list[dict]) -> str:
    """A hash of every cell of the rows, in order: which results a summary describes."""
    import hashlib

    text = json.dumps(rows, sort_keys=True, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def _marker(result) -> str:
    """The page's record of what it describes: settings, grid and rows (see
    :func:`summary_is_current`)."""
    rows = result.rows
    what = f"{result.spec.fingerprint} {_grid_hash(rows)} {_rows_hash(rows)}"
    return f"<meta name='lapform-campaign' content='{what}'>"


def summary_is_current(result) -> bool:
    """Whether both summaries in the folder describe these rows, with these settings.

    A missing or unreadable file, or one written for another grid, other rows or other
    settings (a run interrupted between the two files, say), is not current.
    """
    rows = result.rows
    try:
        old = json.loads(result.summary_json.read_text(encoding="utf-8"))
        with open(result.summary_html, "rb") as fh:
            head = fh.read(4096).decode("utf-8", errors="replace")
    except (OSError, ValueError, UnicodeDecodeError):
        return False
    return (
        isinstance(old, dict)
        and old.get("grid") == _grid_hash(rows)
        and old.get("table") == _rows_hash(rows)
        and old.get("fingerprint") == result.spec.fingerprint
        and head.startswith(f"{PAGE_START}\n{_marker(result)}\n")
    )


def write_summary(result) -> None:
    """``summary.html`` and ``summary.json`` beside the table, each replaced atomically.

    Both are rendered before either file is replaced, and Ctrl-C waits for the two
    replacements (then interrupts), so an interrupt leaves both files of one run: the
    new ones, or the ones before, which the next run finds stale and writes again.
    """
    from ._campaign import _sigint_deferred, _write_atomic
    from .report import _json_safe

    text = json.dumps(_json_safe(summary_dict(result)), indent=1, allow_nan=False) + "\n"
    page = summary_html(result)
    with _sigint_deferred():
        _write_atomic(result.summary_html, page)
        _write_atomic(result.summary_json, text)
