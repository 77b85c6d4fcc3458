"""The paper's CCD schedule for one set of target frames, resolved once per hand.

Three stages, repeated (Fujiki et al. 2004, section 3.4): the elbow joints, the
wrist joints, then each digit from its last joint back to its MP (thumb: CM)
joint; child first within a stage. Each joint drives the seen targets beyond it
in the kinematic tree, so any frames work. The DIP-PIP coupling turns a finger's
PIP step into a coupled PIP + DIP step (``docs/ik.md``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

from handpin.model import DIGIT_JOINTS, ELBOW_JOINTS, FINGERS, WRIST_JOINTS

if TYPE_CHECKING:
    from handpin.model import HandModel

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
    """The schedule of one target set: its three stages of steps and what the arm steps need."""

    stages: tuple[tuple[Step, ...], ...]  # elbow, wrist, digits
    deferred: tuple[bool, ...]  # per target: a digit joint moves it (the digit stage can still reach it)
    arm_anchor: bool  # a seen target is moved by the arm alone (e.g. the wrist marker)
    key: tuple[object, ...]  # the hand's memo key of this plan, for what is derived from it


def _beyond(hand: HandModel, frame_ids: tuple[int, ...]) -> list[set[int]]:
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


def build_plan(
    hand: HandModel, frame_ids: tuple[int, ...], seen: tuple[bool, ...], coupled: bool, hard: bool = False
) -> Plan:
    """The schedule for these target frames (only the seen ones are driven), kept by the hand.

    ``hard``: the coupling is a constraint (DIP = ratio x PIP): a coupled finger has no DIP step.
    """
    hard = hard and coupled
    key = ("ik.plan", frame_ids, seen, coupled, hard)
    return hand.memo(key, lambda: _build(hand, frame_ids, seen, coupled, hard, key))


def _build(
    hand: HandModel,
    frame_ids: tuple[int, ...],
    seen: tuple[bool, ...],
    coupled: bool,
    hard: bool,
    key: tuple[object, ...],
) -> Plan:
    """The :class:`Plan` of :func:`build_plan`, built."""
    moved_by = _beyond(hand, frame_ids)
    qi = hand.q_index

    def targets_of(index: int) -> tuple[int, ...]:
        return tuple(k for k, joints in enumerate(moved_by) if seen[k] and index in joints)

    def single(name: str, partner: int = -1) -> Step:
        return Step(SINGLE, qi[name], partner, targets_of(qi[name]), (), name)

    stages = [tuple(single(j) for j in reversed(ELBOW_JOINTS)), tuple(single(j) for j in reversed(WRIST_JOINTS))]
    digits: list[Step] = []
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
    driven = tuple(tuple(s for s in stage if s.targets) for stage in stages)
    digit_joints = {qi[j] for joints in DIGIT_JOINTS.values() for j in joints}
    deferred = tuple(bool(joints & digit_joints) for joints in moved_by)
    anchor = any(seen[k] and moved_by[k] and not deferred[k] for k in range(len(frame_ids)))
    return Plan(driven, deferred, anchor, key)
