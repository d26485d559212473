"""Stabilising diagonal gains D (:ref:`concepts-gains`).

The follower loop ṗ_f = −D_f (L_ff p_f + L_fl p_l) is stable exactly when every
eigenvalue of D_f L_ff has positive real part; the formation margin is
min Re λ(D_f L_ff). The margin is positively homogeneous in D, so every design is made
under a bound |d_i| <= bound and, optionally, inside a deployment region (delay, sample
period, damping, speed).

One dispatcher, :func:`design_gains`, and one private module per method, the way
``scipy.optimize.minimize`` dispatches: each method is ``design(problem, options)`` on
one block of L_ff, returns the candidates it evaluated and declares the options it
reads (``_problem``): ``_ballantine`` (Ballantine's induction, and the candidate stage
every method starts from), ``_nlp`` (multi-start local search: ``_bfgs``, nonsmooth BFGS
on a soft-min continuation, or ``_ipopt``, CasADi/IPOPT), ``_sdp`` (cvxpy + Clarabel
LMIs) and ``_auto`` (all of them but the SDP). Besides: ``_slp`` (a sequential-LP
polish), ``_region`` (deployment regions and limits), ``_robust`` (the margin that
survives gain errors and saturation).
"""

from ._design import DENSE_WARN_FOLLOWERS, METHODS, GainDesign, default_effort, design_gains
from ._region import DeploymentLimits, Region, deployment_limits
from ._robust import RobustMargin, robust_margin
from ._spectrum import follower_block, formation_margin, gain_spectrum

__all__ = [
    "DENSE_WARN_FOLLOWERS",
    "METHODS",
    "DeploymentLimits",
    "GainDesign",
    "Region",
    "RobustMargin",
    "default_effort",
    "deployment_limits",
    "design_gains",
    "follower_block",
    "formation_margin",
    "gain_spectrum",
    "robust_margin",
]
