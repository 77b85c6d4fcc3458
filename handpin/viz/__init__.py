"""The live meshcat view: the viewer the tracker feeds, and its server, scene and drawing process.

:class:`~handpin.viz.viewer.HandViewer` is the entry point; the headless
browser helper (:mod:`~handpin.viz.browser`) is for screenshots and tests.
"""
