"""Vision: from camera images to 3-D marker positions in the left-camera frame.

The colour table labels pixels (:mod:`~handpin.vision.lut`), blobs of the labels give the markers'
centroids (:mod:`~handpin.vision.blobs`, :mod:`~handpin.vision.markers`), partly covered and hidden markers
are corrected or filled in (:mod:`~handpin.vision.partial`, :mod:`~handpin.vision.occlusion`), and the
stereo rig triangulates them (:mod:`~handpin.vision.stereo`), calibrated from chessboard images
(:mod:`~handpin.vision.calibration`). The reasoning behind each step is in ``docs/vision.md``.
"""
