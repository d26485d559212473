"""lapform: formation control design for multi-robot teams with the complex Laplacian.

The pipeline follows the method one concept per module: :mod:`lapform.graph`
(two-rootedness), :mod:`lapform.formation` (shapes and similarity), :mod:`lapform.weights`
(complex weight design), :mod:`lapform.gains` (stabilising gains),
:mod:`lapform.scenario` (scenario files).
"""

from importlib.metadata import PackageNotFoundError, version

from .certify import Certificate, RecheckResult, certify, recheck
from .exceptions import (
    DegenerateDesignError,
    GraphConditionError,
    InfeasibleError,
    InputError,
    InvalidFormationError,
    InvalidGraphError,
    LapformError,
    LapformWarning,
    NoPathError,
    NotTwoRootedError,
    NumericalError,
    ScenarioError,
)
from .formation import Formation, SimilarityFit, as_formation
from .gains import (
    DeploymentLimits,
    GainDesign,
    Region,
    deployment_limits,
    design_gains,
    follower_block,
    formation_margin,
    gain_spectrum,
)
from .graph import (
    EdgeList,
    TwoRootedResult,
    Witness,
    as_edge_list,
    check_two_rooted,
    find_roots,
    random_two_rooted,
)
from .planning import (
    GridMap,
    Path,
    SpeedProfile,
    node_velocities,
    plan_path,
    shortcut,
    speed_profile,
)
from .scenario import Scenario, builtin_scenarios, load_scenario
from .simulate import Trajectory, simulate
from .solver import SolverStats
from .system import FormationSystem, design, realify
from .weights import (
    ComplexLaplacian,
    LaplacianCheck,
    design_weights,
    laplacian_from_matrix,
    laplacian_from_weights,
    velocity_laplacian,
)

try:
    __version__ = version("lapform")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0"

__all__ = [
    "Certificate",
    "ComplexLaplacian",
    "DegenerateDesignError",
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
    "Path",
    "RecheckResult",
    "Region",
    "Scenario",
    "ScenarioError",
    "SimilarityFit",
    "SolverStats",
    "SpeedProfile",
    "Trajectory",
    "TwoRootedResult",
    "Witness",
    "__version__",
    "as_edge_list",
    "as_formation",
    "builtin_scenarios",
    "certify",
    "check_two_rooted",
    "deployment_limits",
    "design",
    "design_gains",
    "design_weights",
    "find_roots",
    "follower_block",
    "formation_margin",
    "gain_spectrum",
    "laplacian_from_matrix",
    "laplacian_from_weights",
    "load_scenario",
    "node_velocities",
    "plan_path",
    "random_two_rooted",
    "realify",
    "recheck",
    "shortcut",
    "simulate",
    "speed_profile",
    "velocity_laplacian",
]
