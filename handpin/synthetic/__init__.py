"""Synthetic stereo data with ground truth: a virtual rig, a renderer of the hand, a scene.

- :func:`virtual_rig` -- two 640x480 pinhole cameras with mild distortion over the hand;
  :func:`rig_for_hand` aims it at a given hand's working volume.
- :class:`HandRenderer`, :func:`render_view`, :func:`render_stereo` -- the hand model
  at any q drawn as shaded primitives in depth order, with its six markers.
- :class:`SyntheticScene`, :func:`demo_sequence`, :func:`write_sequence` -- frames of
  natural motions over clutter, light and noise, with :class:`FrameTruth` per frame;
  ``room=`` :class:`RoomClutter` adds objects in the marker colours in 3-D
  (:mod:`handpin.synthetic.room`); :mod:`handpin.synthetic.scenarios` has the
  mirrored-hand and swapped-cameras set-ups.
"""

from handpin.synthetic.render import VISIBLE_COVERAGE, Balls, HandRenderer, Light, View, render_stereo, render_view
from handpin.synthetic.rig import Camera, rig_for_hand, virtual_rig
from handpin.synthetic.room import RoomClutter
from handpin.synthetic.room_objects import ClutterTruth
from handpin.synthetic.scene import FrameTruth, Lighting, SensorNoise, SyntheticScene, demo_sequence, write_sequence

__all__ = [
    "VISIBLE_COVERAGE",
    "Balls",
    "Camera",
    "ClutterTruth",
    "FrameTruth",
    "HandRenderer",
    "Light",
    "Lighting",
    "RoomClutter",
    "SensorNoise",
    "SyntheticScene",
    "View",
    "demo_sequence",
    "render_stereo",
    "render_view",
    "rig_for_hand",
    "virtual_rig",
    "write_sequence",
]
