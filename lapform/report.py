"""Stability reports: one self-contained HTML page, ``report.json`` and the figures.

The report is built only from an :class:`~lapform.pipeline.Analysis` (and its
``to_dict()``): the team and its graphs, the two-rootedness verdict with its certificate
paths or witness, the weights and their residuals, the gains and the eigenvalue map, the
deployment limits (delay margin, largest sample period, damping, speed) and, when the
scenario asks for one, the deployment region and whether the deployed gains keep to it,
the numeric and exact certificate, the simulation, and the versions of lapform and its
solvers. Every string that comes from a scenario file is HTML-escaped; figures are
embedded as base64 PNG (the navigation's animation as a base64 GIF) so the page needs no
network. Files are written to a temporary folder first and moved into place at the end,
so a failed run leaves nothing half-way.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import shutil
import tempfile
from importlib import metadata
from pathlib import Path

import numpy as np

__all__ = ["build_report", "versions"]

_PACKAGES = (
    "lapform",
    "numpy",
    "scipy",
    "networkx",
    "numba",
    "control",
    "cvxpy",
    "clarabel",
    "casadi",
    "python-flint",
    "threadpoolctl",
    "matplotlib",
)

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2rem auto;
max-width:70rem;padding:0 1rem;color:#222;line-height:1.45}
h1{margin-bottom:.2rem}h2{border-bottom:1px solid #ccc;padding-bottom:.2rem;margin-top:2rem}
table{border-collapse:collapse;margin:.5rem 0}td,th{border:1px solid #ddd;padding:.2rem .5rem;
text-align:right;font-variant-numeric:tabular-nums}th{background:#f4f4f4}
td.l,th.l{text-align:left}.ok{color:#11772d;font-weight:600}.bad{color:#b00020;font-weight:600}
figure{margin:1rem 0}figure img{max-width:100%;border:1px solid #eee}
figcaption{font-size:.9rem;color:#555}code{background:#f6f6f6;padding:0 .2rem}
.verdict{font-size:1.3rem;padding:.6rem 1rem;border-radius:.3rem;display:inline-block}
.verdict.ok{background:#e6f4ea}.verdict.bad{background:#fde7e9}
"""


def versions() -> dict[str, str]:
    """Installed versions of lapform and the libraries it relies on."""
    out = {}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _c(z) -> str:
    z = complex(z)
    return f"{z.real:+.4f} {z.imag:+.4f}j"


def _mark(ok: bool, yes: str = "yes", no: str = "no") -> str:
    return f'<span class="ok">{_e(yes)}</span>' if ok else f'<span class="bad">{_e(no)}</span>'


def _figure_html(path: Path, caption: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    kind = "gif" if path.suffix.lower() == ".gif" else "png"
    return (
        f'<figure><img alt="{_e(caption)}" src="data:image/{kind};base64,{data}">'
        f"<figcaption>{_e(caption)}</figcaption></figure>"
    )


def _table(head, rows, left=()) -> str:
    cls = ['class="l"' if i in left else "" for i in range(len(head))]
    out = [
        "<table><tr>"
        + "".join(f"<th {c}>{_e(h)}</th>" for c, h in zip(cls, head, strict=True))
        + "</tr>"
    ]
    for row in rows:
        out.append(
            "<tr>" + "".join(f"<td {c}>{v}</td>" for c, v in zip(cls, row, strict=True)) + "</tr>"
        )
    out.append("</table>")
    return "".join(out)


#: The four numbers of a loop's spectrum (``lapform.gains._region.spectrum_limits``).
_LIMIT_KEYS = ("delay_margin", "max_sample_period", "damping", "max_modulus")


def _num(value) -> float | None:
    """A float for JSON, ``None`` for inf/nan (an unstable loop's damping, say)."""
    value = float(value)
    return value if math.isfinite(value) else None


def _json_safe(value):
    """``value`` with every inf/nan float replaced by ``None``, so report.json is strict JSON.

    (An unstable certificate's damping is inf; ``json.dumps`` would write ``Infinity``,
    which ``JSON.parse`` and most other readers reject.)
    """
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def _g(value, unit: str = "") -> str:
    """A deployment number as text: 4 significant digits, ``–`` when not finite."""
    if value is None or not math.isfinite(value):
        return "–"
    return f"{value:.4g}{unit}"


def _region(analysis):
    """The deployment region the scenario asks for, built as :func:`~lapform.analyse` does."""
    from .pipeline import _deployment_regions

    return _deployment_regions(analysis.scenario)[0]


def _deployment(analysis, region) -> dict | None:
    """The deployment numbers of the analysis, JSON-safe (``report.json["deployment"]``).

    ``delay_margin`` and ``max_sample_period`` (both loops), ``formation`` and
    ``velocity`` (each loop's four numbers, from the certificate), ``designed`` (the
    designed gains' numbers, when gains were designed) and ``region`` (``None``, or the
    region with its description, which gains it was checked for, the verdict and the
    deployed gains' :func:`~lapform.deployment_limits`). The deployed gains are the
    system's (the certified ones), checked as :func:`~lapform.analyse` checks them:
    designed gains with the design's slack, the scenario's own as stated.
    """
    from .exceptions import InputError
    from .gains import deployment_limits, gain_spectrum

    cert, sysm = analysis.certificate, analysis.system
    if cert is None or sysm is None or not cert.limits:
        return None

    def loop(lim: dict) -> dict:
        return {k: _num(lim[k]) for k in _LIMIT_KEYS}

    out: dict = {
        "stable": bool(cert.stable),
        "delay_margin": _num(cert.delay_margin),
        "max_sample_period": _num(cert.max_sample_period),
        "formation": loop(cert.limits["formation"]),
        "velocity": loop(cert.limits["velocity"]),
        "designed": None,
        "region": None,
    }
    gd = analysis.gains
    lap = analysis.laplacian
    same = gd is not None and np.array_equal(np.asarray(gd.d), np.asarray(sysm.d))
    out["formation"]["gains"] = "system = designed" if same else "system"
    if gd is not None and not same:
        out["designed"] = loop({k: getattr(gd, k) for k in _LIMIT_KEYS})
        out["designed"]["gains"] = "designed"
    if not region.active:
        return out

    b = sysm.blocks(sparse=False)
    spectra = {
        "formation": np.linalg.eigvals(b["D_f"][:, None] * b["L_ff"]),
        "velocity": np.linalg.eigvals(b["H_ff"]),
    }
    if out["designed"] is not None:
        spectra["designed"] = gain_spectrum(lap, gd.d)
    from .pipeline import _deployment_regions

    # as analyse checks them: designed gains with the design's slack, the rest as stated
    stated = _deployment_regions(analysis.scenario)[1]
    designed = {"designed"} | ({"formation"} if analysis.system_gains == "designed" else set())
    for key, lam in spectra.items():
        bad = (region if key in designed else stated).violations(lam)
        out[key]["in_region"] = not bad
        out[key]["violations"] = bad
    deployed = "formation"  # the system's gains: the certified ones, as analyse checks
    try:
        limits = deployment_limits(lap, sysm.d).to_dict()
    except InputError:  # an unstable loop has no transient to measure
        limits = None
    held = region if analysis.system_gains == "designed" else stated
    out["region"] = {
        **held.to_dict(),
        "description": held.describe(),
        "deployed_gains": out[deployed]["gains"],
        "satisfied": out[deployed]["in_region"] and out["velocity"]["in_region"],
        "deployed_limits": limits,
    }
    return out


#: The errors the report measures the deployed gains against when the scenario names none.
REPORT_RELATIVE_ERROR = 1e-2
REPORT_MIN_SCALING = 0.1


def _robust(analysis) -> dict | None:
    """What the deployed gains keep under per-robot errors (``report.json["robust"]``):
    :func:`~lapform.robust_margin` at the scenario's ``relative_error`` and
    ``min_scaling``, else at 1 % and [0.1, 1] (the analysis's own when it was made at
    those); ``None`` without a stable system."""
    from .exceptions import InputError
    from .gains import robust_margin

    sysm, lap = analysis.system, analysis.laplacian
    if sysm is None or lap is None or not sysm.formation_margin() > 0:
        return None
    opts = analysis.scenario.gain_options
    eps = opts.get("relative_error", REPORT_RELATIVE_ERROR)
    s_min = opts.get("min_scaling", REPORT_MIN_SCALING)
    r = analysis.robust
    if r is None or (r.relative_error, r.min_scaling) != (eps, s_min):
        try:
            r = robust_margin(lap, sysm.d, relative_error=eps, min_scaling=s_min)
        except InputError:  # a block too large to analyse dense
            return None
    out = r.to_dict()
    # the per-robot vectors stay in the analysis; the report keeps the numbers
    for key in ("worst_error", "worst_scaling", "structured_condition", "condition"):
        out.pop(key)
    out["max_structured_condition"] = r.max_structured_condition
    out["why_fragile"] = r.why_fragile
    out["declared"] = "relative_error" in opts or "min_scaling" in opts
    return out


def _robust_html(rob: dict) -> list[str]:
    """The paragraph and table of what survives per-robot errors."""
    eps, s_min = rob["relative_error"], rob["min_scaling"]
    source = "the scenario's [gains]" if rob["declared"] else "lapform's defaults"
    out = [
        "<h3>What survives on robots</h3>",
        f"<p>Each robot's gain off by a complex relative error of up to {eps:g}, and each "
        f"robot's command scaled by its own saturation factor in [{s_min:g}, 1] ({_e(source)}; "
        f"see <code>lapform.robust_margin</code>).</p>",
    ]

    def pct(v):
        return "–" if v is None else f"{100 * v:.1f} %"

    rows = [
        ["nominal margin", _e(_g(rob["margin"]))],
        [f"worst margin found at relative error {eps:g}", _e(_g(rob["worst"]))],
        ["share of the margin kept", pct(rob["kept"])],
        ["first-order estimate", _e(_g(rob["first_order"]))],
        [
            f"rigorous lower bound ({_e(rob['lower_method'])})",
            _e(_g(rob["lower_bound"])),
        ],
        [f"worst margin found under scalings in [{s_min:g}, 1]", _e(_g(rob["scaled_worst"]))],
        ["largest structured condition number c_k", _e(_g(rob["max_structured_condition"]))],
    ]
    if rob["scaled_lower_bound"] is not None:
        rows.append(
            ["certified under every scaling (diagonal Lyapunov)", _e(_g(rob["scaled_lower_bound"]))]
        )
    out.append(_table(["", "value"], rows, left=(0,)))
    if rob["fragile"]:
        out.append(f"<p><b>Fragile:</b> {_e(rob['why_fragile'])}.</p>")
    return out


def _deployment_html(dep: dict) -> list[str]:
    """The deployment paragraph and table of the gains section."""
    out = ["<h3>Deployment limits</h3>"]
    if dep["stable"]:
        out.append(
            f"<p>Both loops of the certified system tolerate a uniform feedback delay up to "
            f"<b>{_e(_g(dep['delay_margin'], ' s'))}</b> (delay margin, min (π/2 − |arg λ|)/|λ|)"
            f" and a forward-Euler / zero-order-hold sample period up to "
            f"<b>{_e(_g(dep['max_sample_period'], ' s'))}</b> (min 2 Re λ/|λ|²).</p>"
        )
    else:
        out.append(
            "<p>The system is not stable: it tolerates no feedback delay and no sample "
            "period (both limits are 0).</p>"
        )
    reg = dep["region"]
    rows = []
    for key, name in (
        ("formation", "formation D_f L_ff"),
        ("designed", "formation D_f L_ff"),
        ("velocity", "velocity H_ff"),
    ):
        lim = dep[key]
        if lim is None:
            continue
        row = [
            _e(name),
            _e(lim.get("gains", "–")),
            _e(_g(lim["delay_margin"])),
            _e(_g(lim["max_sample_period"])),
            _e(_g(lim["damping"])),
            _e(_g(lim["max_modulus"])),
        ]
        if reg is not None:
            row.append(_mark(lim["in_region"]))
        rows.append(row)
    head = [
        "loop",
        "gains",
        "delay margin (s)",
        "max sample period (s)",
        "damping max|Im λ|/Re λ",
        "max |λ| (1/s)",
    ]
    out.append(_table(head + (["in region"] if reg is not None else []), rows, left=(0, 1)))
    if reg is None:
        return out
    verdict = _mark(reg["satisfied"], "satisfy it", "do NOT satisfy it")
    out.append(
        f"<p>Deployment region asked for: <b>{_e(reg['description'])}</b>. The deployed "
        f"gains ({_e(reg['deployed_gains'])}) and the velocity loop {verdict}.</p>"
    )
    bad = [
        f"<li>{_e(name)}: {_e(v)}</li>"
        for key, name in (
            ("formation", "formation loop, system gains"),
            ("designed", "formation loop, designed gains"),
            ("velocity", "velocity loop"),
        )
        if dep[key] is not None
        for v in dep[key]["violations"]
    ]
    if bad:
        out.append("<ul>" + "".join(bad) + "</ul>")
    lim = reg["deployed_limits"]
    if lim is not None and lim["transient_norm"] is None:
        out.append(
            "<p>The transient of the deployed gains was not computed: this team has more "
            "followers than <code>deployment_limits</code> takes on by default (its cost "
            "is O(k³) at each of a few hundred time points); "
            "<code>lapform.deployment_limits(laplacian, gains, transient=True)</code> "
            "computes it.</p>"
        )
    elif lim is not None:
        out.append(
            f"<p>Transient of the deployed gains: peak max‖exp(−Mt)‖ = "
            f"<b>{_e(_g(lim['transient_peak']))}</b>, path ∫‖M exp(−Mt)‖dt = "
            f"<b>{_e(_g(lim['transient_path'], ' m'))}</b> per unit initial error "
            f"(a speed-limited robot drives this path, whatever the scale of D).</p>"
        )
    return out


def _plot_team(analysis, path: Path) -> None:
    """The shape with the position graph (left) and the velocity graph (right)."""
    from matplotlib.figure import Figure

    s = analysis.scenario
    pts = s.formation.points
    fig = Figure(figsize=(10, 4.5), layout="constrained")
    for ax, graph, title in zip(
        fig.subplots(1, 2),
        (s.position_graph, s.velocity_graph),
        ("position graph (complex weights)", "velocity graph"),
        strict=True,
    ):
        for j, i in graph.pairs():
            ax.annotate(
                "",
                xy=(pts[i].real, pts[i].imag),
                xytext=(pts[j].real, pts[j].imag),
                arrowprops={
                    "arrowstyle": "-|>",
                    "color": "#666",
                    "shrinkA": 9,
                    "shrinkB": 9,
                    "lw": 1.0,
                    "connectionstyle": "arc3,rad=0.15",
                },
            )
        lead = list(s.leaders)
        foll = [v for v in range(s.n) if v not in lead]
        ax.scatter(pts[foll].real, pts[foll].imag, s=260, c="#4c72b0", zorder=3, label="followers")
        ax.scatter(
            pts[lead].real,
            pts[lead].imag,
            s=300,
            c="#dd8452",
            marker="s",
            zorder=3,
            label="leaders",
        )
        if s.n <= 60:
            for v in range(s.n):
                ax.text(
                    pts[v].real,
                    pts[v].imag,
                    str(v),
                    ha="center",
                    va="center",
                    color="white",
                    fontsize=8,
                    zorder=4,
                )
        ax.set_title(title)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (shape units)")
        ax.set_ylabel("y")
        ax.margins(0.15)
        ax.legend(loc="best", fontsize=8)
    fig.savefig(path, dpi=110)


def _figures(analysis, folder: Path, region) -> list[tuple[Path, str]]:
    from . import plotting

    made: list[tuple[Path, str]] = []
    team = folder / "team.png"
    _plot_team(analysis, team)
    made.append(
        (
            team,
            "The formation shape ξ with the sensing graphs (edge j → i: i listens "
            "to j); leaders are squares.",
        )
    )
    if analysis.system is not None:
        # the region the system's gains are held to (see _deployment)
        from .pipeline import _deployment_regions

        design_region, stated = _deployment_regions(analysis.scenario)
        held = design_region if analysis.system_gains == "designed" else stated
        ax = plotting.plot_eigenvalues(analysis.system, region=held)
        p = plotting.save_figure(ax.figure, folder / "eigenvalues.png")
        shaded = f"; shaded: the deployment region ({held.describe()})" if held.active else ""
        made.append(
            (p, f"Eigenvalues of D_f L_ff (and H_ff) with the formation margin marked{shaded}.")
        )
        gd = analysis.gains
        if region.active and gd is not None and not np.array_equal(gd.d, analysis.system.d):
            # a design to compare with the scenario's gains: where it puts the spectrum,
            # with the region it was designed for
            ax = plotting.plot_eigenvalues(analysis.laplacian, gd.d, region=design_region)
            p = plotting.save_figure(ax.figure, folder / "eigenvalues_designed.png")
            ours = f"; shaded: the region it was designed for ({design_region.describe()})"
            made.append((p, f"Eigenvalues of D_f L_ff under the designed gains{ours}."))
    tr = analysis.trajectory
    if tr is not None:
        edges = analysis.scenario.position_graph.pairs()
        ax = plotting.plot_trajectories(tr, graph=edges)
        made.append(
            (
                plotting.save_figure(ax.figure, folder / "trajectories.png"),
                "Robot trajectories with the formation at the start, middle and end.",
            )
        )
        ax = plotting.plot_formation_error(tr)
        made.append(
            (
                plotting.save_figure(ax.figure, folder / "formation_error.png"),
                "Formation error: distance from the similar formations of ξ.",
            )
        )
    nav = analysis.navigation
    if nav is not None and hasattr(nav, "figures"):
        from .animation import FPS, FRAMES, save_animation

        made.append(
            (
                save_animation(nav, folder / "navigation.gif"),
                f"The run as an animation ({FRAMES / FPS:g} s, looping): the map with the "
                f"planned path (dashed) and a close-up that follows the team, every robot a "
                f"disc of its body radius; the formation's outline, its enclosing disk "
                f"(dotted) and a trail behind every robot. Top: time, radius R and scale κ, "
                f"rotation θ of the best similar formation.",
            )
        )
        made.extend(nav.figures(folder))
    return made


def _sections(analysis, data: dict, figs: dict[str, str]) -> list[str]:
    s = analysis.scenario
    out = []
    # team
    out.append("<h2>The team</h2>")
    out.append(
        f"<p>{s.n} robots, leaders {s.leaders[0]} and {s.leaders[1]}; "
        f"{s.position_graph.m} position edges, {s.velocity_graph.m} velocity edges. "
        f"Source: <code>{_e(s.source)}</code>.</p>"
    )
    if s.description:
        out.append(f"<p>{_e(s.description)}</p>")
    out.append(figs.get("team", ""))
    # two-rootedness
    tr = analysis.two_rooted
    out.append("<h2>Two-rootedness</h2>")
    if tr is not None:
        out.append(f"<p>{_mark(tr.ok, 'verified', 'FAILED')}: {_e(tr.summary())}</p>")
        if analysis.paths:
            rows = [
                [str(v), _e(" → ".join(map(str, p1))), _e(" → ".join(map(str, p2)))]
                for v, (p1, p2) in analysis.paths.items()
            ]
            out.append(
                "<p>Certificate: two internally disjoint paths from the leaders to every "
                "follower (Menger).</p>"
            )
            out.append(_table(["follower", "from leader 1", "from leader 2"], rows, left=(1, 2)))
        if not tr.ok:
            rows = [
                [str(f["node"]), "unreachable" if f["cut"] is None else str(f["cut"])]
                for f in tr.to_dict()["failing"][:40]
            ]
            out.append(_table(["follower", "cut off by losing"], rows))
    # weights
    if analysis.laplacian is not None:
        lap = analysis.laplacian
        out.append("<h2>Complex weights</h2>")
        out.append(
            f"<p>Laplacian used: <b>{_e(lap.method)}</b> "
            f"({'the scenario' + chr(39) + 's own' if lap.method == 'matrix' else 'designed'}"
            f"); {lap.edge_list.m} weighted edges.</p>"
        )
        g = lap.edge_list
        order = np.lexsort((g.sources, g.targets))[:60]
        design_w = analysis.designed.weights if analysis.designed is not None else {}
        rows = []
        for k in order:
            j, i = int(g.sources[k]), int(g.targets[k])
            rows.append(
                [
                    str(i),
                    str(j),
                    _c(lap.values[k]),
                    _c(design_w[(j, i)]) if (j, i) in design_w else "–",
                ]
            )
        out.append(_table(["i", "j", "w_ij (used)", "w_ij (least-norm)"], rows))
        rows = []
        for label, chk in analysis.checks.items():
            rows.append(
                [
                    _e(label),
                    _mark(chk.ok),
                    str(chk.rank),
                    str(chk.required_rank),
                    f"{chk.max_row_sum:.2e}",
                    f"{chk.max_shape_residual:.2e}",
                    _e(chk.rank_method),
                ]
            )
        out.append(
            _table(["check", "ok", "rank", "need", "max|L·1|", "max|L·ξ|", "how"], rows, left=(0,))
        )
    # gains
    if analysis.system is not None:
        out.append("<h2>Gains and margin</h2>")
        sysm = analysis.system
        gd = analysis.gains
        rows = []
        for v in range(s.n):
            lead = v in s.leaders
            rows.append(
                [
                    str(v) + (" (leader)" if lead else ""),
                    _c(sysm.d[v]),
                    _c(gd.d[v]) if gd is not None else "–",
                ]
            )
        out.append(_table(["agent", "d (system)", "d (designed)"], rows, left=(0,)))
        line = f"Formation margin of the system: <b>{sysm.formation_margin():.6g}</b>"
        if gd is not None:
            line += (
                f"; designed gains ({_e(gd.method)}, |d| ≤ {gd.bound:g}): "
                f"<b>{gd.margin:.6g}</b>; candidates "
                + ", ".join(f"{_e(k)} {v:.4g}" for k, v in gd.candidates.items())
            )
        out.append(f"<p>{line}.</p>")
        if gd is not None and gd.notes:
            out.append("<ul>" + "".join(f"<li>{_e(n)}</li>" for n in gd.notes) + "</ul>")
        if data.get("deployment") is not None:
            out.extend(_deployment_html(data["deployment"]))
        if data.get("robust") is not None:
            out.extend(_robust_html(data["robust"]))
        out.append(figs.get("eigenvalues", ""))
        out.append(figs.get("eigenvalues_designed", ""))
    # certificate
    cert = analysis.certificate
    if cert is not None:
        out.append("<h2>Certificate</h2>")
        out.append(
            f"<p>Numerically (python-control): {_mark(cert.stable, 'stable', 'NOT stable')}"
            f"; formation margin {cert.formation_margin:.6g}, velocity margin "
            f"{cert.velocity_margin:.6g}, decay rate {cert.decay_rate:.4g}.</p>"
        )
        if cert.lyapunov_ok is False:
            ly = cert.lyapunov
            out.append(
                f"<p>Lyapunov matrix: <b>failed in floating point</b> (min eig P = "
                f"{ly['min_eig_P']:.3g}, max eig(AᵀP + PA) = {ly['max_eig_AtP_PA']:.3g}, "
                f"residual {ly['residual']:.1e}): the loop is too ill-conditioned for a "
                f"numeric Lyapunov proof; the verdict rests on the eigenvalues.</p>"
            )
        elif cert.lyapunov.get("min_eig_P") is not None:
            ly = cert.lyapunov
            out.append(
                f"<p>Lyapunov matrix from <code>control.lyap</code>: min eig P = "
                f"{ly['min_eig_P']:.3g} &gt; 0, max eig(AᵀP + PA) = "
                f"{ly['max_eig_AtP_PA']:.3g} &lt; 0, residual {ly['residual']:.1e}; DC "
                f"gain equals −L_ff⁻¹L_fl to {cert.dcgain_error:.1e}.</p>"
            )
        if cert.exact is not None:
            rows = [
                [_mark(st["ok"], "proven", "failed"), _e(st["claim"]), _e(st.get("why", ""))]
                for st in cert.exact["steps"]
            ]
            out.append(
                "<p>Exact rational proof (python-flint), re-checkable from "
                "<code>report.json</code> with <code>lapform.recheck</code>:</p>"
            )
            out.append(_table(["", "claim", "why not"], rows, left=(1, 2)))
    # simulation
    if analysis.trajectory is not None:
        sim = data["simulation"]
        out.append("<h2>Simulation</h2>")
        out.append(
            f"<p>{sim['duration']:g} s, {sim['samples']} samples ({_e(sim['method'])}); "
            f"final formation error {sim['final_formation_error']:.3e}.</p>"
        )
        out.append(figs.get("trajectories", ""))
        out.append(figs.get("formation_error", ""))
    nav = data.get("navigation")
    if nav is not None:
        out.append("<h2>Navigation</h2>")
        out.append(
            "<table>"
            + "".join(
                f"<tr><th class='l'>{_e(k)}</th><td>{_e(v)}</td></tr>"
                for k, v in nav.items()
                if not isinstance(v, (list, dict))
            )
            + "</table>"
        )
        dep = nav.get("deployed")
        if dep is not None:
            out.append(
                "<p>Deployed loop: "
                + _e(
                    f"sampled every {dep['control_period']:g} s, speed limit "
                    f"{dep['max_speed']:g} m/s, safety filter keeping robots "
                    f"{dep['safety_distance']:g} m apart and {dep['wall_distance']:g} m from "
                    f"walls; closest pair {dep['min_inter_robot_distance']:.3f} m; filter "
                    f"active on {100 * dep['filter_active_fraction']:.1f} % of steps, "
                    f"{len(dep['stops'])} stops"
                )
                + ".</p>"
            )
        for key in (
            "navigation",
            "navigation_path",
            "navigation_run",
            "navigation_radius",
            "navigation_safety",
        ):
            out.append(figs.get(key, ""))
    # versions
    out.append("<h2>Versions</h2>")
    out.append(
        _table(["package", "version"], [[_e(k), _e(v)] for k, v in versions().items()], left=(0, 1))
    )
    return out


def build_report(analysis, out_dir) -> Path:
    """Write ``report.html``, ``report.json`` and ``figures/`` for an analysis.

    Parameters
    ----------
    analysis : Analysis
    out_dir : str or Path
        The folder to write to (created; existing report files are replaced).

    Returns
    -------
    Path
        The path of ``report.html``.

    Notes
    -----
    ``report.json`` is ``analysis.to_dict()`` with ``versions`` and ``deployment``: the
    delay margin and largest sample period of both loops, each loop's four deployment
    numbers, and the region the scenario's ``[gains]`` ask for with its verdict and the
    deployed gains' transient (see ``_deployment``); ``None`` without a system; and
    ``robust``, what the deployed gains keep under per-robot gain errors and saturation
    scalings (see ``_robust``). It is strict JSON: an infinite or undefined number (an
    unstable loop's damping) is ``null``.
    """
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    try:
        (tmp / "figures").mkdir()
        region = _region(analysis)
        made = _figures(analysis, tmp / "figures", region)
        figs = {p.stem: _figure_html(p, cap) for p, cap in made}
        data = analysis.to_dict()
        data["deployment"] = _deployment(analysis, region)
        data["robust"] = _robust(analysis)
        data["versions"] = versions()
        (tmp / "report.json").write_text(
            json.dumps(_json_safe(data), indent=1, allow_nan=False), encoding="utf-8"
        )
        s = analysis.scenario
        verdict = "VERIFIED" if analysis.ok else "FAILS VERIFICATION"
        reasons = "".join(f"<li>{_e(r)}</li>" for r in analysis.failures)
        page = [
            "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
            f"<title>lapform report: {_e(s.name)}</title><style>{_CSS}</style></head><body>",
            f"<h1>Stability report: {_e(s.name)}</h1>",
            f"<p class='verdict {'ok' if analysis.ok else 'bad'}'>{verdict}</p>",
            f"<ul>{reasons}</ul>" if reasons else "",
            "".join(f"<p><i>Note: {_e(n)}</i></p>" for n in analysis.notes),
            *_sections(analysis, data, figs),
            "</body></html>",
        ]
        (tmp / "report.html").write_text("\n".join(page), encoding="utf-8")
        out.mkdir(exist_ok=True)
        if (out / "figures").exists():
            shutil.rmtree(out / "figures")
        os.replace(tmp / "figures", out / "figures")
        for name in ("report.json", "report.html"):
            os.replace(tmp / name, out / name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out / "report.html"
