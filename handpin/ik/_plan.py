"""The paper's CCD schedule, resolved once per model and target set.

Fujiki et al. 2004, section 3.4, run CCD in three stages and repeat them:

1. the elbow joints, with every target (the wrist marker and the five tips);
2. the wrist joints, with the targets beyond the wrist (the five fingertips);
3. each digit from its last joint back to its MP joint (the thumb to its CM
   joint), with the digit's own targets.

Within a stage, joints go child first (the CCD order of the paper's Fig. 5).
A joint drives every seen target whose frame lies beyond it in the kinematic
tree, so any frames work: the six markers, the five tips, or all 21 keypoints.

With the DIP-PIP coupling on, a finger's PIP step becomes a coupled step that
turns the PIP by d and the DIP by ratio * d together (one coordinate along the
coupling), and the DIP step is kept for what the data says beyond the ratio --
unless the coupling is hard: then the coupled step is the finger's only flexion
coordinate and each finger has three (MP yaw, MP pitch, flexion) for its marker.
"""

from __future__ import annotations

import weakref
from typing import NamedTuple

from handpin.model import DIGIT_JOINTS, ELBOW_JOINTS, FINGERS, WRIST_JOINTS

SINGLE, COUPLED = 0, 1


class Step(NamedTuple):
    """One CCD step: a joint (or the coupled PIP+DIP pair) and the targets it moves.

    ``qi``: index in q and column of the joint Jacobian (revolute joints: nq == nv).
    ``partner``: for a COUPLED step the DIP's index; for the DIP step of a coupled
    finger the PIP's index (the coupling prior links them); else -1.
    ``targets``: seen target rows beyond this joint; ``distal``: for a COUPLED step,
    the subset beyond the DIP (the others lie between PIP and DIP).
    """

    kind: int
    qi: int
    partner: int
    targets: tuple[int, ...]
    distal: tuple[int, ...]
    name: str


class Plan(NamedTuple):
    stages: tuple[tuple[Step, ...], ...]  # elbow, wrist, digits
    deferred: tuple[bool, ...]  # per target: a digit joint moves it (the digit stage can still reach it)
    arm_anchor: bool  # a seen target is moved by the arm alone (e.g. the wrist marker)


_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _beyond(hand, frame_ids):
    """For each frame, the set of q indices of the joints that move it.

    A frame at its parent joint's origin (a joint keypoint) is not moved by that joint.
    """
    model = hand.model
    out = []
    for fid in frame_ids:
        frame = model.frames[fid]
        parent = frame.parentJoint
        joints = [j for j in model.supports[parent] if j > 0]
        if joints and float(abs(frame.placement.translation).max()) < 1e-12:
            joints = joints[:-1]
        out.append({model.idx_qs[j] for j in joints})
    return out


def build_plan(hand, frame_ids: tuple[int, ...], seen: tuple[bool, ...], coupled: bool,
               hard: bool = False) -> Plan:
    """The schedule for these target frames (only the seen ones are driven).

    ``hard``: the coupling is a constraint (DIP = ratio x PIP): a coupled finger has no DIP step.
    """
    hard = hard and coupled
    key = (frame_ids, seen, coupled, hard)
    per_hand = _CACHE.setdefault(hand, {})
    if key in per_hand:
        return per_hand[key]
    moved_by = _beyond(hand, frame_ids)
    qi = hand.q_index

    def targets_of(index):
        return tuple(k for k, joints in enumerate(moved_by) if seen[k] and index in joints)

    def single(name, partner=-1):
        return Step(SINGLE, qi[name], partner, targets_of(qi[name]), (), name)

    stages = [tuple(single(j) for j in reversed(ELBOW_JOINTS)), tuple(single(j) for j in reversed(WRIST_JOINTS))]
    digits = []
    for digit, joints in DIGIT_JOINTS.items():
        for name in reversed(joints):
            if coupled and digit in FINGERS and name == f"{digit}_pip":
                dip = qi[f"{digit}_dip"]
                all_t = targets_of(qi[name])
                distal = tuple(k for k in all_t if dip in moved_by[k])
                digits.append(Step(COUPLED, qi[name], dip, all_t, distal, name))
            elif coupled and digit in FINGERS and name == f"{digit}_dip":
                if not hard:
                    digits.append(single(name, partner=qi[f"{digit}_pip"]))
            else:
                digits.append(single(name))
    stages.append(tuple(digits))
    stages = tuple(tuple(s for s in stage if s.targets) for stage in stages)
    digit_joints = {qi[j] for joints in DIGIT_JOINTS.values() for j in joints}
    deferred = tuple(bool(joints & digit_joints) for joints in moved_by)
    anchor = any(seen[k] and moved_by[k] and not deferred[k] for k in range(len(frame_ids)))
    plan = Plan(stages, deferred, anchor)
    per_hand[key] = plan
    return plan
