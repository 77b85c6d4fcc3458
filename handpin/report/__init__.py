"""The report of a poses file (``plot.py``): its series as arrays, their figures, and the HTML page.

:func:`~handpin.report.series.report_series` turns a file's frame records (the Poses JSONL
objects, as :func:`handpin.io.poses_file.read_poses` gives them) into plain arrays;
:mod:`~handpin.report.figures` draws them with matplotlib (an optional extra, imported only
when drawing); :mod:`~handpin.report.page` writes the figures into one self-contained HTML page.
Nothing here reads files: the reading is the command's (``handpin/cli/plot.py``).
"""
