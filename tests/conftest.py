"""Fixtures shared by the test modules."""

import pytest

import handpin


@pytest.fixture(scope="module")
def hand():
    """The default hand model (right, hand_length 0.20 m), one per test module."""
    return handpin.load_hand()


@pytest.fixture(scope="module")
def lut():
    """The fixed default colour table."""
    return handpin.ColorLUT.default()
