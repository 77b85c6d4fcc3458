"""The tracker's registration from the neutral-pose hold, and its checks.

:class:`NeutralRegistrar` feeds each unregistered frame's markers to a
:class:`~handpin.registration.hold.NeutralHold`, fits the camera -> model similarity once
the hold is complete (:func:`~handpin.registration.neutral_check.check_neutral_fit`), and
says why it was refused, or which marker it did without. A marker the fit left
out as off (a blob of its colour behind it, say) is dropped afterwards while it
stays where it was in the hold.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import numpy as np

from handpin.exceptions import InputError
from handpin.registration.hold import NeutralHold
from handpin.registration.neutral_check import check_neutral_fit
from handpin.registration.proportions import registration_shape
from handpin.shape.hand import DIGITS

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.registration.neutral_check import NeutralCheck
    from handpin.registration.neutral_fit import RegistrationFit
    from handpin.registration.similarity import Registration
    from handpin.types import BoolArray, FloatArray

LOG_EVERY = 60  # [frames] a changed registration problem is logged at most this often (the same one once)
OFF_REASON = "off in the neutral pose, still there"  # a reason: the marker the registration left out as off
OFF_HINT = "a same-coloured object behind it?"  # why a marker is off while the other five fit the neutral pose


def check_registration_fits(registration: Registration | None, hand: HandModel) -> None:
    """A registration fitted to another model (side, hand length, proportions) would map the markers wrongly."""
    if registration is None:
        return
    if registration.side is not None and registration.side != hand.side:
        raise InputError(
            f"the registration was fitted to a {registration.side} hand, the model is a {hand.side} "
            "hand; use the same side or register again"
        )
    shape = registration_shape(registration)
    if shape is not None:
        ours = np.array([v for d in hand.shape.digits.values() for v in (*d.base, *d.lengths)])
        theirs = np.array([v for d in shape.digits.values() for v in (*d.base, *d.lengths)])
        if np.abs(ours - theirs).max() > 1e-6:
            raise InputError(
                "the registration was fitted with its own hand proportions (hand length "
                f"{registration.hand_length:.3f} m); track with the model it describes (no --shape or "
                "--hand-length), or register again"
            )
        return
    if registration.hand_length is not None and abs(registration.hand_length - hand.hand_length) > 1e-6:
        raise InputError(
            f"the registration was fitted to a model with hand_length {registration.hand_length:.3f} m, "
            f"the model has {hand.hand_length:.3f} m; use the same hand length or register again"
        )


class NeutralRegistrar:
    """The neutral-pose hold, its fit, the last problem, and the marker left out as off.

    Args:
        hand: the model the markers are fitted to.
        camera_centers: (2, 3) the cameras' centres [m, left camera] (the fit checks the hand faces them).
        log: called with a one-line message (waiting, refused, done).
        frames, spread: the hold (:class:`~handpin.registration.hold.NeutralHold`).
        spare: how many markers the hold and its fit may do without (0 or 1).
        with_scale: estimate the camera -> model scale.
        max_rms_mm: a fit with a larger RMS residual [mm] is refused.
        swap: the hold's (F, 6, 3) markers triangulated with the images exchanged (the
            camera-order hypothesis); None skips it.

    Attributes:
        problem: the last reason a registration was refused (or another problem
            reported); None if none, or once registered.
        off: the marker left out as off, and where it was in the hold [m, camera]; None if none.
    """

    def __init__(
        self,
        hand: HandModel,
        camera_centers: FloatArray,
        log: Callable[[str], None],
        *,
        frames: int,
        spread: float,
        spare: int,
        with_scale: bool,
        max_rms_mm: float,
        swap: Callable[[FloatArray], FloatArray] | None = None,
    ) -> None:
        self.hand = hand
        self.log = log
        self.hold = NeutralHold(frames, spread, spare=spare)
        self.problem: str | None = None
        self.off: tuple[int, FloatArray] | None = None
        self._camera_centers = camera_centers
        self._spread = spread
        self._spare = spare
        self._with_scale = with_scale
        self._max_rms_mm = max_rms_mm
        self._swap = swap
        self._announced = False
        self._logged: tuple[str | None, int] = (None, 0)  # the last problem logged, and when (frame count)

    def add(self, points_cam: FloatArray, frame: int, reasons: tuple[str | None, ...]) -> RegistrationFit | None:
        """Add the frame to the hold; once it is complete, the fit if it is accepted (else None).

        The fit may do without one marker (``spare``): one the hold left out (not
        triangulated, or not still, for another hold length), or one that is off
        while the other five fit; the log line then names it and why.

        Args:
            points_cam: (6, 3) this frame's markers [m, left camera], NaN = none.
            frame: the tracker's frame count (paces the problem log).
            reasons: per marker why it was not triangulated in this frame (None = it was).
        """
        if not self._announced:
            self.log(
                "registering: hold the hand still in the neutral pose (flat, fingers straight, "
                "forearm on the table) with all six markers in view"
            )
            self._announced = True
        if not self.hold.add(points_cam):
            return None
        samples = self.hold.samples()
        try:
            check = check_neutral_fit(
                self.hand,
                samples,
                with_scale=self._with_scale,
                max_rms_mm=self._max_rms_mm,
                camera_centers=self._camera_centers,
                leave_out_one=self._spare > 0,
                swapped_cam=None if self._swap is None else self._swap(samples),
            )
        except InputError as exc:
            self.hold.reset()
            self.report(f"neutral pose not accepted: {exc}", frame)
            return None
        if not check.ok:
            self.hold.reset()
            self.report(check.message, frame)
            return None
        fit = check.fit
        self.problem = None
        self.log(self._registered_line(check, reasons))
        if check.left_out is not None and np.isfinite(check.left_out_mm):
            self.off = (check.left_out, np.median(self.hold.samples()[:, check.left_out], axis=0))
        return fit

    def _registered_line(self, check: NeutralCheck, reasons: tuple[str | None, ...]) -> str:
        """The log line of an accepted fit: the marker done without, residual, scale, size, proportions."""
        fit = check.fit
        implied = (fit.registration.hand_length or self.hand.hand_length) / fit.registration.scale
        without = (
            ""
            if check.left_out is None
            else f" without the {self.hand.marker_names[check.left_out]} marker ({self._why_left_out(check, reasons)})"
        )
        of = "" if check.left_out is None else f" of the other {len(self.hand.marker_names) - 1}"
        factors = fit.registration.proportions
        reach = (
            ""
            if factors is None
            else "; reach "
            + " ".join(f"{d} {f:.2f}" for d, f in zip(DIGITS, factors, strict=False))
            + f", spacing {factors[-1]:.2f}"
        )
        return (
            f"registered{without} from {self.hold.collected} frames: residual {fit.rms_mm:.1f} mm RMS{of}, "
            f"scale {fit.registration.scale:.3f} (your hand is about {implied:.3f} m long{reach})"
        )

    def still_off(self, points_cam: FloatArray, valid: BoolArray) -> int | None:
        """Drop the marker the registration left out as off while it stays where it was in the hold (in place).

        Its centroid there was pulled off (by a blob of its colour behind it, say),
        so it is not fed to the IK until it has moved away from that place; from
        then on it is a marker like the others. Returns its index if it was dropped.
        """
        if self.off is None:
            return None
        k, where = self.off
        if not valid[k]:
            return None
        if np.linalg.norm(points_cam[k] - where) > self._spread:
            self.off = None
            return None
        points_cam[k], valid[k] = np.nan, False
        return k

    def _why_left_out(self, check: NeutralCheck, reasons: tuple[str | None, ...]) -> str:
        """Why an accepted neutral-pose fit does without its ``left_out`` marker, as a phrase."""
        if np.isfinite(check.left_out_mm):
            return f"{check.left_out_mm:.0f} mm off: {OFF_HINT}"
        why = self.hold.why_left_out() or "not triangulated in the hold"
        k = check.left_out
        assert k is not None
        reason = reasons[k]  # in the last frame of the hold
        return f"{why}: {reason}" if reason else why

    def report(self, message: str, frame: int) -> None:
        """Record why the hand is not registered; log it when it changes, at most every ``LOG_EVERY`` frames."""
        self.problem = message
        last, when = self._logged
        if message != last and (last is None or frame - when >= LOG_EVERY):
            self.log(message)
            self._logged = (message, frame)
