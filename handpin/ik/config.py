"""The IK solvers' settings, checked once: :class:`SolverConfig` (what both share) and :class:`CCDConfig`.

:class:`~handpin.ik.dls.DLSConfig` lives with the baseline solver it configures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, TypeVar

from handpin.checks import is_nonnegative, is_positive, is_real
from handpin.exceptions import InputError
from handpin.ik.priors import Priors

__all__ = ["CCDConfig", "SolverConfig", "check_positive"]


def check_positive(name: str, value: object, integer: bool = False) -> None:
    """Raise an :class:`InputError` unless ``value`` is a finite number > 0 (an ``int`` with ``integer``)."""
    if not is_positive(value) or (integer and not isinstance(value, int)):
        raise InputError(f"{name} must be a positive {'integer' if integer else 'number'}, got {value!r}")


_C = TypeVar("_C", bound="SolverConfig")


@dataclass(frozen=True, kw_only=True)
class SolverConfig:
    """Settings common to :class:`CCDConfig` and :class:`~handpin.ik.dls.DLSConfig`.

    Attributes:
        tol: [m] converged when every seen target is within this distance.
        max_step: [rad] damping: the largest turn of one joint in one step or iteration.
        stall: stop early when a sweep (CCD) or an accepted step (DLS) lowers the objective by
            less than this fraction of the squared target error.
        weights: (K,) per-target weights >= 0 (None: all 1), in target order.
        priors: the priors of :mod:`handpin.ik.priors` (default on); ``Priors.none()`` for none.

    Every field is keyword-only (the two solvers' configs have different fields).
    """

    tol: float = 0.5e-3
    max_step: float = 0.35
    stall: float = 0.2
    weights: tuple[float, ...] | None = None
    priors: Priors = field(default_factory=Priors)

    @classmethod
    def resolve(cls: type[_C], config: object) -> _C:
        """``config`` itself, or this class's defaults for None; an :class:`InputError` for anything else."""
        if config is None:
            return cls()
        if not isinstance(config, cls):
            raise InputError(f"config must be a {cls.__name__}, got {type(config).__name__}")
        return config

    def __post_init__(self) -> None:
        check_positive("tol", self.tol)
        check_positive("max_step", self.max_step)
        if not (is_real(self.stall) and 0 <= self.stall < 1):
            raise InputError(f"stall must be a fraction in [0, 1), got {self.stall!r}")
        if self.weights is not None:
            try:
                weights = tuple(float(w) for w in self.weights)
            except (TypeError, ValueError):
                raise InputError(f"weights must be None or a sequence of numbers >= 0, got {self.weights!r}") from None
            if not all(0 <= w < math.inf for w in weights):
                raise InputError(f"weights must be finite and >= 0, got {weights}")
            object.__setattr__(self, "weights", weights)
        if not isinstance(self.priors, Priors):
            raise InputError(f"priors must be a handpin.ik.priors.Priors, got {type(self.priors).__name__}")


@dataclass(frozen=True, kw_only=True)
class CCDConfig(SolverConfig):
    """Settings of :func:`solve_ccd`.

    Attributes:
        tol: [m] converged when every seen target is within this distance.
        max_sweeps: cap on the sweeps (elbow, wrist, digits) per solve.
        max_step: [rad] damping: the largest turn of one joint in one step.
        stall: stop early when a sweep lowers the objective by less than this
            fraction of the squared target error: noisy targets are never all
            within ``tol``, and a warm-started tracker carries what is left to
            the next frame.
        weights: (K,) per-target weights >= 0 (None: all 1), in target order.
        arm_tip_weight: factor on the weight, in the elbow and wrist steps, of a
            target a digit can still move (a fingertip). None: the digits' prior
            stiffness, with the tips placed as the digits at their prior centre
            would place them; 1: the paper's arm steps, every target alike.
        priors: the priors (default on); ``Priors.none()`` for the paper's plain CCD.
        hard_coupling: with the priors' DIP-PIP coupling on, hold DIP = ratio x PIP exactly
            (each seen finger's DIP is set so at the start): the coupled PIP + DIP step is the
            finger's one flexion coordinate, so a finger has three for its 3-D marker.
        palm_steps: turn each arm joint with the digits following, at the minimiser of the
            objective reduced to the arm, which resolves the palm-orientation null space.
            Needs a prior on every digit joint and one target per digit (e.g. the six
            markers); else the arm steps of ``arm_tip_weight``.
        digit_blocks: after the palm steps, move each digit to the minimiser of its own
            linearised problem (a closed-form block update of its 3-6 joints); False: the
            digits only follow the arm to first order.
        palm_passes: cyclic passes over the arm joints within one palm stage.
        settled: [m] a digit whose marker is within this of where its block's linearised
            model put it takes no 1-D steps in that sweep (0: every digit steps, slower at
            the same accuracy).
        every_sweep: run the digits' exact 1-D steps in every sweep; False (faster): only in
            the final sweep (the last, or the one whose palm stage reached ``tol`` or stalled),
            earlier sweeps update the digits as blocks.

    Every field is keyword-only. ``docs/ik.md`` explains the palm steps, the blocks and
    the arm tip weights.
    """

    max_sweeps: int = 30
    arm_tip_weight: float | None = None
    hard_coupling: bool = True
    palm_steps: bool = True
    digit_blocks: bool = True
    palm_passes: int = 16
    settled: float = 0.1e-3
    every_sweep: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        check_positive("max_sweeps", self.max_sweeps, integer=True)
        check_positive("palm_passes", self.palm_passes, integer=True)
        if not is_nonnegative(self.settled):
            raise InputError(f"settled must be a distance >= 0 in metres, got {self.settled!r}")
        for name in ("hard_coupling", "palm_steps", "digit_blocks", "every_sweep"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if self.arm_tip_weight is not None and (
            not isinstance(self.arm_tip_weight, (int, float)) or not 0 < self.arm_tip_weight <= 1
        ):
            raise InputError(f"arm_tip_weight must be None or in (0, 1], got {self.arm_tip_weight!r}")

    @classmethod
    def paper(cls, **overrides: Any) -> CCDConfig:
        """Plain CCD as in Fujiki et al. 2004: limits, damping and the warm start, no priors."""
        return cls(
            priors=Priors.none(),
            arm_tip_weight=1.0,
            hard_coupling=False,
            palm_steps=False,
            digit_blocks=False,
            settled=0.0,
            **overrides,
        )
