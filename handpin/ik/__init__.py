"""Inverse kinematics: fit the hand model's joint angles to 3-D targets.

:func:`solve_ccd` is the tracker's solver (cyclic coordinate descent with
priors); :func:`solve_dls` is the damped-least-squares baseline on the same
objective. Modules starting with ``_`` are the CCD's private kernels; the
method is described in ``docs/ik.md``.
"""

from handpin.ik.ccd import solve_ccd
from handpin.ik.config import CCDConfig, SolverConfig
from handpin.ik.dls import DLSConfig, solve_dls
from handpin.ik.priors import Priors
from handpin.ik.problem import IKResult

__all__ = ["CCDConfig", "DLSConfig", "IKResult", "Priors", "SolverConfig", "solve_ccd", "solve_dls"]
