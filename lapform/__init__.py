"""lapform: formation control design for multi-robot teams with the complex Laplacian.

The pipeline follows the method one concept per module: :mod:`lapform.graph`
(two-rootedness), :mod:`lapform.formation` (shapes and similarity), :mod:`lapform.weights`
(complex weight design), :mod:`lapform.gains` (stabilising gains),
:mod:`lapform.scenario` (scenario files).
"""

from importlib import import_module

#: Where each public name lives: ``{submodule: names}``. The names are imported on first
#: use (PEP 562), so ``import lapform`` and the command line's usage errors stay instant;
#: numpy, scipy and the solvers load with the first function that needs them.
_SOURCES = {
    "_build": ("SystemBuild", "build_system"),
    "_campaign": ("CampaignResult", "CampaignSpec", "campaign", "load_campaign"),
    "_certify": ("Certificate", "RecheckResult", "certify", "recheck"),
    "exceptions": (
        "DegenerateDesignError",
        "GraphConditionError",
        "InfeasibleError",
        "InputError",
        "InvalidFormationError",
        "InvalidGraphError",
        "LapformError",
        "LapformWarning",
        "NoPathError",
        "NotTwoRootedError",
        "NumericalError",
        "ScenarioError",
    ),
    "deploy": (
        "Agent",
        "ArenaFit",
        "Controller",
        "DeployRun",
        "Unicycle",
        "fit_to_arena",
        "sampled_limits",
    ),
    "formation": ("Formation", "SimilarityFit", "as_formation"),
    "robot": ("Robot", "load_robot"),
    "gains": (
        "DeploymentLimits",
        "GainDesign",
        "Region",
        "RobustMargin",
        "deployment_limits",
        "design_gains",
        "follower_block",
        "formation_margin",
        "gain_spectrum",
        "robust_margin",
    ),
    "graph": (
        "EdgeList",
        "TwoRootedResult",
        "Witness",
        "as_edge_list",
        "check_two_rooted",
        "find_roots",
        "random_swarm",
        "random_two_rooted",
    ),
    "planning": (
        "GridMap",
        "PlannedPath",
        "SpeedProfile",
        "node_velocities",
        "plan_path",
        "shortcut",
        "speed_profile",
    ),
    "safety": ("SafetyFilter", "SafetyStep"),
    "scenario": ("Scenario", "builtin_scenarios", "load_scenario"),
    "_simulate": ("Trajectory", "simulate"),
    "solver": ("SolverStats",),
    "system": ("FormationSystem", "design", "realify"),
    "weights": (
        "ComplexLaplacian",
        "LaplacianCheck",
        "design_weights",
        "laplacian_from_matrix",
        "laplacian_from_weights",
        "velocity_laplacian",
    ),
}
_HOME = {name: module for module, names in _SOURCES.items() for name in names}

#: Submodules reachable as attributes without an import statement (``lapform.gains``), as
#: they were when ``import lapform`` loaded them all.
_SUBMODULES = frozenset(_SOURCES) | {"animation", "navigation", "pipeline", "plotting", "report"}

__all__ = [
    "Agent",
    "ArenaFit",
    "CampaignResult",
    "CampaignSpec",
    "Certificate",
    "ComplexLaplacian",
    "Controller",
    "DegenerateDesignError",
    "DeployRun",
    "DeploymentLimits",
    "EdgeList",
    "Formation",
    "FormationSystem",
    "GainDesign",
    "GraphConditionError",
    "GridMap",
    "InfeasibleError",
    "InputError",
    "InvalidFormationError",
    "InvalidGraphError",
    "LapformError",
    "LapformWarning",
    "LaplacianCheck",
    "NoPathError",
    "NotTwoRootedError",
    "NumericalError",
    "PlannedPath",
    "RecheckResult",
    "Region",
    "Robot",
    "RobustMargin",
    "SafetyFilter",
    "SafetyStep",
    "Scenario",
    "ScenarioError",
    "SimilarityFit",
    "SolverStats",
    "SpeedProfile",
    "SystemBuild",
    "Trajectory",
    "TwoRootedResult",
    "Unicycle",
    "Witness",
    "__version__",
    "as_edge_list",
    "as_formation",
    "build_system",
    "builtin_scenarios",
    "campaign",
    "certify",
    "check_two_rooted",
    "deployment_limits",
    "design",
    "design_gains",
    "design_weights",
    "find_roots",
    "fit_to_arena",
    "follower_block",
    "formation_margin",
    "gain_spectrum",
    "laplacian_from_matrix",
    "laplacian_from_weights",
    "load_campaign",
    "load_robot",
    "load_scenario",
    "node_velocities",
    "plan_path",
    "random_swarm",
    "random_two_rooted",
    "realify",
    "recheck",
    "robust_margin",
    "sampled_limits",
    "shortcut",
    "simulate",
    "speed_profile",
    "velocity_laplacian",
]


def __getattr__(name: str):
    """Import a public name from its submodule on first use, and keep it (PEP 562)."""
    if name in _HOME:
        value = getattr(import_module(f".{_HOME[name]}", __name__), name)
    elif name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            value = version("lapform")
        except PackageNotFoundError:  # pragma: no cover - running from a source tree
            value = "0.0.0"
    elif name in _SUBMODULES:
        return import_module(f".{name}", __name__)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__) | {m for m in _SUBMODULES if m[0] != "_"})
