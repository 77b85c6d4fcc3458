"""``benchmark.py e2e --sizes``: its command line (the run itself is a benchmark, not a test)."""

import pytest

from benchmarks import main
from benchmarks.e2e_sizes import format_sizes, image_sizes


def test_sizes_are_parsed_and_a_bad_one_is_a_usage_error(capsys):
    assert image_sizes("640x480, 1920X1080") == [(640, 480), (1920, 1080)]
    with pytest.raises(SystemExit) as exit_info:
        main(["e2e", "--sizes", "640x480,1080p"])
    assert exit_info.value.code == 2
    assert "got '1080p'" in capsys.readouterr().err


def test_the_table_shows_the_ratio_the_budget_and_the_paper():
    row = {"fps": 100.0, "detect": 1.0, "triangulate": 0.1, "ik": 0.4, "total": 2.0, "search": 5.0, "decode": 3.0}
    big = dict(row, total=3.0, decode=20.0)
    paper = {"fps": 25.0, "detect": 6.0, "triangulate": 0.2, "ik": 0.5, "total": 7.0}
    text = format_sizes({(640, 480): row, (1920, 1080): big, "paper": paper}, [(640, 480), (1920, 1080)])
    assert "| handpin | 1920x1080 | 100 | 1.00 | 0.10 | 0.40 | 3.00 | x1.50 | 5.00 | 20.00 | 23.00 | 10.33 |" in text
    assert "x4.0 the paper's fps" in text
