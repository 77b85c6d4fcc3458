"""The hand-like group: which pairs form the neutral hand when nothing predicts the markers."""

import numpy as np

from handpin.synthetic.rig import rig_for_hand
from handpin.vision.hand_group import fit_template


def _random_offset(rng, low, high):
    """A 3-D offset [m] of random direction and a length uniform in [low, high)."""
    direction = rng.normal(0.0, 1.0, 3)
    return direction * rng.uniform(low, high) / np.linalg.norm(direction)


def test_a_wrong_pair_dropped_does_not_keep_the_look_alike_it_drew(hand):
    """The thumb seen only on the wall, a white ball near the wrist: once the thumb is dropped, the wrist's own pair.

    With the wall's thumb in the fit the ball may fit the rest better than the wrist; the choice is made again
    without the marker dropped (seeded random placements, 15-30 cm off for the thumb, 7-12 cm for the ball).
    """
    _, cMm = rig_for_hand(hand)
    template = hand.marker_positions(hand.neutral())
    markers = template @ cMm.rotation.T + cMm.translation
    rng = np.random.default_rng(0)
    marker_of = np.array([0, 0, 1, 2, 3, 4, 5])  # pairs: the wrist, the ball, the wall's thumb, the four fingers
    for _ in range(40):
        ball = markers[0] + _random_offset(rng, 0.07, 0.12)
        wall_thumb = markers[1] + _random_offset(rng, 0.15, 0.30)
        points = np.vstack([markers[0], ball, wall_thumb, markers[2:]])
        d = np.linalg.norm(points - np.median(markers, axis=0), axis=1)
        choice, dropped = fit_template(points, marker_of, np.arange(7), d, template)
        assert dropped == [1]
        assert choice == {0: 0, 2: 3, 3: 4, 4: 5, 5: 6}
