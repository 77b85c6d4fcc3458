"""Vision: from camera images to 3-D marker positions in the left-camera frame.

Colour labels (:mod:`~handpin.vision.lut`), blobs and marker detection,
partly covered and hidden markers, the stereo rig with its triangulation, and
the chessboard calibration that produces the rig.
"""
