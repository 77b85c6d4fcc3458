"""What a range-of-motion fit determined, as combinations of the shape: the rest held exactly at the prior."""

import numpy as np

from handpin.calibration._chain import PARAMETERS
from handpin.calibration._combinations import WHOLE, at_prior, complement, determined_combinations, together
from handpin.calibration._solver import GAUGE, N_SHAPE

INDEX = [PARAMETERS.index(f"index_{p}") for p in ("base_x", "proximal", "middle", "distal")]


def _reach_only(sigma0, weights=(1.0, 1.0, 1.0, 1.0)):
    """The posterior covariance when the data measure only the index's reach (to 0.1 mm) and everything else well."""
    prior = np.diag(sigma0**2)
    info = np.zeros((N_SHAPE, N_SHAPE))
    a = np.zeros(N_SHAPE)
    a[INDEX] = weights
    info += np.outer(a, a) / 1e-4**2
    others = np.ones(N_SHAPE, dtype=bool)
    others[INDEX] = False
    info[others, others] += 1.0 / (0.01 * sigma0[others]) ** 2
    return np.linalg.inv(np.linalg.inv(prior) + info)


def test_a_determined_sum_moves_each_part_by_its_prior_share_and_holds_the_split():
    sigma0 = np.full(N_SHAPE, 0.002)
    sigma0[INDEX] = [0.006, 0.005, 0.004, 0.0015]
    determined, whole = determined_combinations(_reach_only(sigma0), sigma0)
    assert not whole[INDEX[:3]].any()
    theta0 = np.linspace(0.01, 0.05, N_SHAPE)
    # a fit that put the whole reach (+6 mm) into the MP joint, and moved the segments apart
    theta = theta0.copy()
    theta[INDEX] += [0.006, 0.002, -0.002, 0.0]
    moved = at_prior(theta, theta0, sigma0, determined)
    step = (moved - theta0)[INDEX]
    assert np.sum(step) > 0.0 and np.all(step[:3] > 0)  # the reach shared, none of it lost
    # along the reach in the prior's proportions (the distal held whole, so its share is the others')
    share = sigma0[INDEX] ** 2 * ~whole[INDEX]
    np.testing.assert_allclose(step / np.sum(step), share / np.sum(share), atol=1e-6)
    held = complement(determined)
    np.testing.assert_allclose(held @ ((moved - theta0) / sigma0), 0.0, atol=1e-12)
    np.testing.assert_array_equal(moved[whole], theta0[whole])  # a part held whole: exactly the prior


def test_a_parameter_the_determined_combinations_hardly_touch_is_held_whole():
    sigma0 = np.full(N_SHAPE, 0.002)
    sigma0[INDEX] = [0.006, 0.005, 0.004, 0.0015]
    _, whole = determined_combinations(_reach_only(sigma0), sigma0)
    distal = INDEX[3]
    assert sigma0[distal] ** 2 / np.sum(sigma0[INDEX] ** 2) < WHOLE and whole[distal]
    assert not whole[INDEX[0]]
    assert not whole[[PARAMETERS.index(g) for g in GAUGE]].any()  # the gauge has its own hold


def test_the_groups_name_what_was_determined_only_together():
    sigma0 = np.full(N_SHAPE, 0.002)
    sigma0[INDEX] = [0.006, 0.005, 0.004, 0.0015]
    determined, whole = determined_combinations(_reach_only(sigma0), sigma0)
    out = whole | np.isin(PARAMETERS, GAUGE)
    pairs = dict(together(complement(determined), out, ("index_proximal", "index_middle")))
    assert set(pairs) == {"index_proximal", "index_middle"}
    assert all(pairs.values())  # at least the one it is most tied to: the split between them is the prior's
    assert all(p.startswith("index_") and p != "index_distal" for partners in pairs.values() for p in partners)
    assert together(complement(determined), out, ()) == ()
