"""The whole design pipeline for one scenario, as plain results.

scenario → two-rootedness → weights → gains → certificate → simulation (→ navigation).
:func:`analyse` runs the steps a scenario asks for and records every verdict; the command
line and the report only read the :class:`Analysis` it returns. A step that fails
verification (a graph that is not two-rooted, a degenerate shape, an unstable design)
ends the pipeline with the reason recorded instead of an exception, so the caller can
report it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from .exceptions import (
    DegenerateDesignError,
    GraphConditionError,
    InfeasibleError,
    NumericalError,
)

__all__ = ["Analysis", "analyse"]

#: Followers for which certificate paths are listed in full.
PATHS_MAX = 60

#: Largest team proven exactly by default (the exact proof grows like n³ with big rationals).
EXACT_MAX = 60


@dataclass(frozen=True, eq=False)
class Analysis:
    """Every result of one pipeline run. ``bool(analysis)`` is ``analysis.ok``.

    Attributes
    ----------
    scenario : Scenario
    two_rooted : TwoRootedResult
    paths : dict
        ``{follower: (path from leader 1, path from leader 2)}`` for up to PATHS_MAX
        followers.
    laplacian : ComplexLaplacian or None
        The Laplacian the system uses (the scenario's own, else the designed one).
    designed : ComplexLaplacian or None
        The least-norm design on the scenario's graph and shape.
    checks : dict
        ``{label: LaplacianCheck}`` for ``"given"``/``"designed"``, numeric and exact.
    gains : GainDesign or None
        The designed gains.
    given_margin : float or None
        The margin of the scenario's own gains, when it gives some.
    system : FormationSystem or None
        The closed loop that was certified (and simulated).
    system_gains : str or None
        Whose gains ``system`` uses: ``"scenario"`` or ``"designed"``.
    certificate : Certificate or None
    robust : RobustMargin or None
        What the system's gains keep under the per-robot errors the scenario's
        ``[gains]`` declare (``relative_error``, ``min_scaling``); None when it declares
        none.
    trajectory : Trajectory or None
    navigation : object or None
    failures : tuple of str
        Why the design fails verification (empty when ok).
    timings : dict
        Seconds per step.
    """

    scenario: object
    two_rooted: object = None
    paths: dict = field(default_factory=dict)
    laplacian: object = None
    designed: object = None
    checks: dict = field(default_factory=dict)
    gains: object = None
    given_margin: float | None = None
    system: object = None
    system_gains: str | None = None
    certificate: object = None
    robust: object = None
    trajectory: object = None
    navigation: object = None
    failures: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    timings: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """Every verification passed."""
        return not self.failures

    def __bool__(self) -> bool:
        return self.ok

    def to_dict(self) -> dict:
        """JSON-safe form of every verdict and number (the report's ``report.json``)."""
        s = self.scenario
        out: dict = {
            "scenario": s.to_dict(),
            "ok": self.ok,
            "failures": list(self.failures),
            "notes": list(self.notes),
            "timings": dict(self.timings),
        }
        if self.two_rooted is not None:
            out["two_rooted"] = self.two_rooted.to_dict()
            out["two_rooted"]["paths"] = {str(k): list(v) for k, v in self.paths.items()}
        if self.laplacian is not None:
            out["laplacian"] = self.laplacian.to_dict()
        if self.designed is not None:
            out["designed_laplacian"] = self.designed.to_dict()
        out["checks"] = {k: v.to_dict() for k, v in self.checks.items()}
        if self.gains is not None:
            out["gains"] = self.gains.to_dict()
        out["given_margin"] = self.given_margin
        if self.system is not None:
            out["system"] = {
                "gains": self.system_gains,
                "formation_margin": self.system.formation_margin(),
                "velocity_margin": self.system.velocity_margin(),
                "d": [[float(z.real), float(z.imag)] for z in self.system.d],
            }
        if self.certificate is not None:
            out["certificate"] = self.certificate.to_dict()
        if self.trajectory is not None:
            tr = self.trajectory
            err = tr.formation_error()
            out["simulation"] = {
                "duration": float(tr.timepts[-1] - tr.timepts[0]),
                "samples": int(tr.timepts.size),
                "method": tr.method,
                "final_formation_error": float(err[-1]),
                "max_formation_error": float(err.max()),
                "final_scale": float(tr.scale()[-1]),
            }
        if self.navigation is not None and hasattr(self.navigation, "to_dict"):
            out["navigation"] = self.navigation.to_dict()
        return out


def _progress_noop(step: str, done: bool, seconds: float) -> None:
    return None


_REGION_KEYS = ("delay", "sample_period", "damping", "max_modulus", "slack")


def _region_options(scenario, *, velocity: bool = False) -> dict:
    """The scenario's ``[gains]`` options, over the region its robot needs.

    With a ``[robot]`` (or ``--robot``), the sample period, delay and modulus bound of
    :meth:`~lapform.Robot.region` fill in what ``[gains]`` does not set. For the
    velocity loop H_ff (``velocity=True``) only the period and the delay: the robot's
    modulus bound is one on the position law D_f L_ff, which acts on the measured
    positions (their noise, the point's acceleration), and no gain design changes H.
    """
    opts = dict(scenario.gain_options)
    robot = getattr(scenario, "robot", None)
    if robot is not None:
        derived, _ = robot.region()
        if velocity:
            derived.pop("max_modulus", None)
        opts = {**derived, **opts}
    return opts


def _velocity_region(scenario):
    """The region H_ff is checked against: as stated (slack 0 unless set), with the
    robot's period and delay (:func:`_region_options`)."""
    from .gains import Region

    opts = _region_options(scenario, velocity=True)
    region = Region(**{k: v for k, v in opts.items() if k in _REGION_KEYS})
    return region if "slack" in opts else replace(region, slack=0.0)


def _deployment_regions(scenario) -> tuple:
    """``(design region, stated region)`` of a scenario's ``[gains]`` region keys (and
    its robot's region, :func:`_region_options`).

    Designed gains are held to the design region, with its slack (0.1 by default); the
    scenario's own gains and H_ff, which no design made robust, to the region as
    stated: slack 0 unless the scenario sets one.
    """
    from .gains import Region

    opts = _region_options(scenario)
    region = Region(**{k: v for k, v in opts.items() if k in _REGION_KEYS})
    stated = region if "slack" in opts else replace(region, slack=0.0)
    return region, stated


def analyse(
    scenario,
    *,
    exact: bool | None = None,
    run_simulation: bool = True,
    run_gain_design: bool = True,
    samples: int = 2001,
    run_navigation: bool = True,
    grid_map=None,
    progress: Callable[[str, bool, float], None] | None = None,
    use_designed_gains: bool = False,
) -> Analysis:
    """Run the pipeline on a scenario and collect every result.

    Parameters
    ----------
    scenario : Scenario or str
        A scenario or a file path / built-in name.
    exact : bool, optional
        Prove the certificate exactly; default: for teams of at most EXACT_MAX agents.
    run_simulation : bool
        Simulate the scenario's motion (needs ``[initial] positions``).
    run_gain_design : bool
        Design gains even when the scenario gives its own (to compare with them).
    samples : int
        Simulation samples over the scenario's duration.
    run_navigation : bool
        Drive the formation through the scenario's ``[navigation]`` map, if it has one.
    grid_map : GridMap, optional
        A map that replaces the scenario's own.
    progress : callable, optional
        ``progress(step, done, seconds)`` is called when a step starts and ends.
    use_designed_gains : bool
        Certify, simulate and navigate with the designed gains even when the scenario
        gives its own (what ``lapform design`` writes); by default a scenario's own gains
        are the ones checked and a design is only compared with them.

    Returns
    -------
    Analysis

    Notes
    -----
    A scenario with a robot (``scenario.robot``, a ``[robot]`` table or ``--robot``)
    is designed for it (``design_gains(..., robot=)``: the region from its period,
    delay and limits), its deployed gains and H_ff are checked against that region
    (what ``[gains]`` sets wins), the exact certificate proves the sampled loop at its
    sample period and the delayed loop at its delay, and the navigation takes its
    radius, clearance, speed, acceleration and period (``navigate(..., robot=)``)
    unless ``[navigation]`` sets them.
    """
    from . import _build
    from . import gains as gains_mod
    from ._certify import certify
    from ._simulate import simulate
    from .graph import check_two_rooted
    from .system import FormationSystem

    scenario = _build._scenario(scenario)
    report = progress or _progress_noop
    timings: dict[str, float] = {}
    failures: list[str] = []
    notes: list[str] = []
    res: dict = {"scenario": scenario}
    exact = scenario.n <= EXACT_MAX if exact is None else exact

    def step(name):
        class _Step:
            def __enter__(self):
                self.t0 = time.perf_counter()
                report(name, False, 0.0)
                return self

            def __exit__(self, *exc):
                timings[name] = time.perf_counter() - self.t0
                report(name, True, timings[name])
                return False

        return _Step()

    def finish():
        return Analysis(**res, failures=tuple(failures), notes=tuple(notes), timings=timings)

    with step("two-rootedness"):
        tr = check_two_rooted(scenario.position_graph, scenario.leaders)
        res["two_rooted"] = tr
        if tr:
            followers = [v for v in range(scenario.n) if v not in scenario.leaders]
            res["paths"] = {v: tr.paths(v) for v in followers[:PATHS_MAX]}
    if not tr:
        failures.append(f"the position graph is not two-rooted: {tr.witness.explain(tr.roots)}")
        return finish()

    checks = {}
    with step("weights"):
        try:
            lap, designed, weight_notes = _build._weights(scenario)
        except (DegenerateDesignError, GraphConditionError, InfeasibleError) as err:
            failures.append(f"weight design: {err}")
            return finish()
        notes.extend(weight_notes)
        res["designed"] = designed
        if lap is not designed:
            checks["given"] = lap.verify()
        checks["designed"] = designed.verify()
        res["laplacian"] = lap
    with step("weights (exact)" if exact else "weights (numeric only)"):
        if exact:
            if "given" in checks:
                checks["given exact"] = lap.verify(exact=True)
            checks["designed exact"] = designed.verify(exact=True)
    res["checks"] = checks
    for label, chk in checks.items():
        if not chk.ok:
            failures.append(f"the {label} Laplacian fails verification: {'; '.join(chk.problems)}")

    try:
        h = _build._velocity(scenario)
    except GraphConditionError as err:
        failures.append(f"velocity graph: {err}")
        return finish()

    gain_design = None
    wants = _build._wants_gain_design(scenario, True if run_gain_design else None)
    if wants and scenario.gains is not None:
        # the design beside given gains is a comparison: skipped where the dense design
        # is beyond reach (hours and gigabytes), and said so
        from .graph import strong_blocks

        _, _, blocks = strong_blocks(lap.blocks(sparse=True)[0])
        largest = max((b.size for b in blocks), default=1)
        if largest > gains_mod.DENSE_WARN_FOLLOWERS:
            wants = False
            notes.append(
                f"gains: no design beside the scenario's gains: its largest strongly "
                f"connected follower block has {largest} followers, beyond the dense "
                f"design (above {gains_mod.DENSE_WARN_FOLLOWERS}); the scenario's gains "
                f"are checked alone"
            )
    if wants:
        with step("gains"):
            try:
                gain_design = gains_mod.design_gains(
                    lap, **_build._gain_options(scenario), robot=scenario.robot
                )
            except (DegenerateDesignError, InfeasibleError) as err:
                failures.append(f"gain design: {err}")
                if scenario.gains is None:
                    return finish()
        res["gains"] = gain_design
    if scenario.gains is not None:
        try:
            res["given_margin"] = gains_mod.formation_margin(lap, scenario.gains)
        except NumericalError as err:
            failures.append(f"the scenario's gains: {err}")
            return finish()
    d, res["system_gains"] = _build._deployed_gains(scenario, gain_design, use_designed_gains)
    region, stated = _deployment_regions(scenario)
    if region.active:
        # the gains the system is certified with are the ones deployed; designed gains
        # are held to the slack they were designed with, the scenario's own gains and
        # H_ff as stated (stable at the delay and period asked for) unless the scenario
        # sets a slack itself
        given = res["system_gains"] == "scenario"
        held = stated if given else region
        bad = held.violations(gains_mod.gain_spectrum(lap, d))
        if bad:
            which = "the scenario's gains" if given else "the designed gains"
            fix = ""
            if given:
                fix = "; `lapform design` replaces them with gains designed for it" + (
                    "" if scenario.robot is None else " (give it the same robot)"
                )
            failures.append(
                f"{which} leave the deployment region ({held.describe()}): " + "; ".join(bad) + fix
            )
        hbad = _velocity_region(scenario).violations(
            gains_mod.gain_spectrum(h.astype(complex), np.ones(scenario.n), leaders=lap.leaders)
        )
        if hbad:
            failures.append(
                "the velocity loop H_ff (not changed by D) leaves the deployment region: "
                + "; ".join(hbad)
            )
    system = FormationSystem(lap, d, h)
    res["system"] = system
    eps = scenario.gain_options.get("relative_error")
    s_min = scenario.gain_options.get("min_scaling")
    if eps is not None or s_min is not None:
        # the deployed gains must survive the errors the scenario declares
        robust = gains_mod.robust_margin(
            lap,
            d,
            relative_error=0.0 if eps is None else eps,
            min_scaling=1.0 if s_min is None else s_min,
        )
        res["robust"] = robust
        if robust.fragile:
            failures.append("the deployed gains are fragile: " + robust.why_fragile)

    # the exact proof also covers the sampled and the delayed loop the region names (the
    # robot's period and delay unless [gains] sets them; the numeric check of both is
    # the region check above, certify takes them only for the exact proof)
    opts = _region_options(scenario)
    deployed = {
        key: opts[key]
        for key in ("sample_period", "delay", "relative_error")
        if exact and opts.get(key) is not None
    }
    with step("certificate (exact)" if exact else "certificate"):
        cert = certify(system, exact=exact, **deployed)
    res["certificate"] = cert
    if not cert.stable:
        worst = cert.offending[0] if cert.offending else None
        where = ""
        if worst is not None:
            z = complex(*worst["eigenvalue"])
            where = f": eigenvalue {z:.4g} of {worst['block']}"
        failures.append(f"the closed loop is not stable{where}")
    elif cert.exact_ok is False:
        bad = [
            s["claim"] + (f" ({s['why']})" if s["why"] else "")
            for s in cert.exact["steps"]
            if not s["ok"]
        ]
        failures.append("the exact proof is incomplete: " + "; ".join(bad))

    if run_simulation and scenario.initial_positions is not None and cert.stable:
        with step("simulation"):
            res["trajectory"] = simulate(
                system,
                scenario.initial_positions,
                timepts=np.linspace(0.0, scenario.duration, samples),
                leader_velocity=scenario.leader_velocity,
                velocities=scenario.initial_velocities,
            )
    if run_navigation and scenario.navigation is not None and cert.stable:
        from .exceptions import NoPathError
        from .navigation import navigate_scenario

        with step("navigation"):
            try:
                nav = dict(scenario.navigation)
                period = scenario.gain_options.get("sample_period")
                if scenario.robot is not None:
                    _check_navigation_speed(scenario, nav)
                    period = None  # the robot's own period (navigate(robot=))
                    if not _robot_can_drive(scenario, nav, system):
                        failures.append(
                            f"navigation: not driven, the robots' sample period "
                            f"{scenario.robot.sample_period:g} s is at or above the largest "
                            "stable one of these gains (see the deployment region above)"
                        )
                        return finish()
                if nav.get("control_period") is None and period is not None:
                    from .deploy import sampled_limits

                    # the robots' loop is the one the gains were designed (or checked)
                    # for; when they cannot run it, that is a failure recorded above
                    if period < sampled_limits(system)["max_dt"]:
                        nav["control_period"] = period
                run = navigate_scenario(system, nav, grid_map, robot=scenario.robot)
            except NoPathError as err:
                failures.append(f"navigation: {err}")
                return finish()
        res["navigation"] = run
        if not run.reached:
            failures.append("navigation: the formation did not reach the goal")
        for robot, t in run.collisions[:3]:
            failures.append(f"navigation: robot {robot} touches an obstacle at t = {t:.2f} s")
        for a, b, t in run.contacts[:3]:
            failures.append(f"navigation: robots {a} and {b} touch at t = {t:.2f} s")
    return finish()


def _check_navigation_speed(scenario, nav: dict) -> None:
    """The deployed navigation needs robots faster than the formation's cruise speed."""
    from .exceptions import ScenarioError

    robot = scenario.robot
    if nav.get("safety") and nav.get("max_speed") is None and nav["speed"] >= robot.speed:
        raise ScenarioError(
            f"{nav['speed']:g} m/s is not below the robot's point speed {robot.speed:.4g} m/s "
            "([robot]): the followers need headroom to hold the formation; lower "
            f"[navigation] speed below {robot.speed:.4g} m/s (or give the real robot)",
            source=scenario.source,
            key="navigation.speed",
        )


def _robot_can_drive(scenario, nav: dict, system) -> bool:
    """Whether the deployed navigation can run at the robot's sample period (a period
    the gains cannot run is a failure the region check records)."""
    from .deploy import sampled_limits

    if not nav.get("safety") or nav.get("control_period") is not None:
        return True
    return scenario.robot.sample_period < sampled_limits(system)["max_dt"]
