"""The settings both IK solvers share, checked once: the base of CCDConfig and DLSConfig."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TypeVar

from handpin.checks import is_positive, is_real
from handpin.exceptions import InputError
from handpin.ik.priors import Priors

__all__ = ["SolverConfig", "check_positive"]


def check_positive(name: str, value: object, integer: bool = False) -> None:
    """Raise an :class:`InputError` unless ``value`` is a finite number > 0 (an ``int`` with ``integer``)."""
    if not is_positive(value) or (integer and not isinstance(value, int)):
        raise InputError(f"{name} must be a positive {'integer' if integer else 'number'}, got {value!r}")

_C = TypeVar("_C", bound="SolverConfig")


@dataclass(frozen=True, kw_only=True)
class SolverConfig:
    """Settings common to :class:`~handpin.ik.ccd.CCDConfig` and :class:`~handpin.ik.dls.DLSConfig`.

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
