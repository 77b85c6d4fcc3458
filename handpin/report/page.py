"""The report as one self-contained HTML page: a summary table, then each figure as an embedded PNG.

Every image is a ``data:image/png;base64`` URL and the style sheet is inline, so the page
opens from a file, copied anywhere, without a network; it has no script.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence

PNG_DATA_URL = "data:image/png;base64,"
_STYLE = """
body { font-family: sans-serif; margin: 1.5em auto; max-width: 1240px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.15em; margin-top: 1.6em; }
table { border-collapse: collapse; } td { padding: 0.15em 1em 0.15em 0; vertical-align: top; }
td:first-child { color: #555; } img { width: 100%; height: auto; display: block; }
""".strip()


def report_html(title: str, summary: Sequence[tuple[str, str]], figures: Sequence[tuple[str, str, bytes]]) -> str:
    """The page's text.

    Args:
        title: the page's heading (e.g. the poses file's name).
        summary: (what, value) rows of the table under the heading.
        figures: (id, title, PNG bytes) of each figure, in order.
    """
    rows = "\n".join(f"<tr><td>{html.escape(k)}</td><td>{html.escape(v)}</td></tr>" for k, v in summary)
    sections = "\n".join(
        f'<section id="{html.escape(name)}">\n<h2>{html.escape(heading)}</h2>\n'
        f'<img alt="{html.escape(heading)}" src="{PNG_DATA_URL}{base64.b64encode(png).decode("ascii")}">\n'
        "</section>"
        for name, heading, png in figures
    )
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n<style>\n{_STYLE}\n</style>\n</head>\n<body>\n"
        f"<h1>{html.escape(title)}</h1>\n<table>\n{rows}\n</table>\n{sections}\n</body>\n</html>\n"
    )
