"""A hand's shape as a parameter vector, written straight into a Pinocchio model.

:func:`handpin.calibrate_shape` changes the shape many times per fit; rendering the
xacro each time would be slow. :class:`ShapeChain` keeps its own copy of a hand's
Pinocchio model and writes the shape parameters (per digit the MP / CM position in
the ``palm`` frame and three segment lengths, each finger's DIP/PIP ratio, the
forearm length) into the joint and frame placements in place; the derivatives of
the markers with respect to them come from the placements too: moving a joint's
placement by ``d`` in its parent joint's frame moves everything beyond it by
``oR_parent @ d`` (``docs/shape.md``).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from handpin.model import DIGITS, FINGERS
from handpin.shape.hand import SEGMENTS

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.shape.hand import HandShape
    from handpin.types import FloatArray

# per digit: the joint placed at its base, the joints / frame placed at the end of its first two segments
_BASE_JOINT = {"thumb": "thumb_cm_yaw", **{f: f"{f}_mp_yaw" for f in FINGERS}}
_SEGMENT_JOINTS = {"thumb": ("thumb_mp_yaw", "thumb_ip"), **{f: (f"{f}_pip", f"{f}_dip") for f in FINGERS}}

_LWA = pin.LOCAL_WORLD_ALIGNED


def parameter_names() -> tuple[str, ...]:
    """The names of the shape parameters in vector order."""
    names: list[str] = []
    for d in DIGITS:
        names += [f"{d}_base_{c}" for c in "xyz"] + [f"{d}_{s}" for s in SEGMENTS[d]]
    names += [f"{f}_dip_pip_ratio" for f in FINGERS]
    names.append("forearm_length")
    return tuple(names)


PARAMETERS = parameter_names()
_INDEX = {n: i for i, n in enumerate(PARAMETERS)}


def shape_vector(shape: HandShape) -> FloatArray:
    """The shape's parameters as a vector (:data:`PARAMETERS` order) [m, ratios]."""
    theta = np.zeros(len(PARAMETERS))
    for d in DIGITS:
        digit = shape.digits[d]
        for c, v in zip("xyz", digit.base, strict=True):
            theta[_INDEX[f"{d}_base_{c}"]] = v
        for s, v in zip(SEGMENTS[d], digit.lengths, strict=True):
            theta[_INDEX[f"{d}_{s}"]] = v
    for f in FINGERS:
        theta[_INDEX[f"{f}_dip_pip_ratio"]] = shape.digits[f].dip_pip_ratio
    theta[_INDEX["forearm_length"]] = shape.forearm_length
    return theta


def vector_shape(theta: FloatArray, template: HandShape) -> HandShape:
    """A HandShape with the parameters ``theta`` and everything else from ``template``."""
    digits = {}
    for d in DIGITS:
        old = template.digits[d]
        x, y, z = (float(theta[_INDEX[f"{d}_base_{c}"]]) for c in "xyz")
        l1, l2, l3 = (float(theta[_INDEX[f"{d}_{s}"]]) for s in SEGMENTS[d])
        base, lengths = (x, y, z), (l1, l2, l3)
        ratio = float(theta[_INDEX[f"{d}_dip_pip_ratio"]]) if d in FINGERS else old.dip_pip_ratio
        digits[d] = dataclasses.replace(old, base=base, lengths=lengths, dip_pip_ratio=ratio)
    return dataclasses.replace(template, digits=digits, forearm_length=float(theta[_INDEX["forearm_length"]]))


class ShapeChain:
    """A private copy of a hand's Pinocchio model whose shape parameters can be set in place.

    Slots are (joint placement or frame placement, component, parameter, scale, offset):
    ``translation[component] = offset + scale * theta[parameter]``. What the hand's
    model does not take from the parameters (the marker heights, the thumb's fixed
    rotations) stays as in the hand it was made from.
    """

    def __init__(self, hand: HandModel) -> None:
        self.hand = hand
        self.model = model = pin.Model(hand.model)
        self.data = model.createData()
        theta0 = shape_vector(hand.shape)
        self.theta = theta0.copy()
        self.marker_ids = [int(i) for i in hand.marker_frame_ids]
        jid, fid = model.getJointId, model.getFrameId
        slots: list[tuple[bool, int, int, int, float, float]] = []  # (is_joint, id, comp, param, scale, offset)
        for d in DIGITS:
            for c in range(3):
                slots.append((True, jid(_BASE_JOINT[d]), c, _INDEX[f"{d}_base_{'xyz'[c]}"], 1.0, 0.0))
            first, second, last = (_INDEX[f"{d}_{s}"] for s in SEGMENTS[d])
            slots.append((True, jid(_SEGMENT_JOINTS[d][0]), 0, first, 1.0, 0.0))
            slots.append((True, jid(_SEGMENT_JOINTS[d][1]), 0, second, 1.0, 0.0))
            for name in (f"{d}_tip", f"{d}_marker"):  # frames along the distal phalanx, in proportion
                x = float(model.frames[fid(name)].placement.translation[0])
                slots.append((False, fid(name), 0, last, x / theta0[last], 0.0))
        fl = _INDEX["forearm_length"]
        slots.append((True, jid("wrist_pitch"), 0, fl, 1.0, 0.0))
        x = float(model.frames[fid("wrist_marker")].placement.translation[0])
        slots.append((False, fid("wrist_marker"), 0, fl, 1.0, x - theta0[fl]))
        self.slots = slots
        # per marker: (parameter, joint whose world rotation carries it, component, scale)
        self.marker_terms: list[list[tuple[int, int, int, float]]] = []
        for m in self.marker_ids:
            parent = model.frames[m].parentJoint
            support = set(model.supports[parent])
            terms = []
            for is_joint, i, c, p, scale, _ in slots:
                if is_joint and i in support:
                    terms.append((p, int(model.parents[i]), c, scale))
                elif not is_joint and i == m:
                    terms.append((p, int(parent), c, scale))
            self.marker_terms.append(terms)
        self.rotation_joints = sorted({j for terms in self.marker_terms for _, j, _, _ in terms})

    def set(self, theta: FloatArray) -> None:
        """Write the shape parameters ``theta`` into the model's placements."""
        self.theta = np.array(theta, dtype=float)
        model = self.model
        for is_joint, i, c, p, scale, offset in self.slots:
            placement = model.jointPlacements[i] if is_joint else model.frames[i].placement
            t = placement.translation.copy()
            t[c] = offset + scale * self.theta[p]
            placement.translation = t

    def markers(self, q: FloatArray) -> FloatArray:
        """(6, 3) marker positions at q [m, model frame]."""
        pin.framesForwardKinematics(self.model, self.data, q)
        oMf = self.data.oMf
        return np.array([oMf[m].translation for m in self.marker_ids])

    def marker_jacobians(self, q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Markers (6, 3), d markers / d q (6, 3, 27) and d markers / d theta (6, 3, P) at q."""
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        oMf, oMi = data.oMf, data.oMi
        pos = np.array([oMf[m].translation for m in self.marker_ids])
        Jq = np.array([pin.getFrameJacobian(model, data, m, _LWA)[:3] for m in self.marker_ids])
        rot = {j: oMi[j].rotation for j in self.rotation_joints}
        Js = np.zeros((len(self.marker_ids), 3, len(PARAMETERS)))
        for k, terms in enumerate(self.marker_terms):
            for p, j, c, scale in terms:
                Js[k, :, p] += scale * rot[j][:, c]
        return pos, Jq, Js
