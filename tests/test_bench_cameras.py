"""``benchmark.py cameras``: its command line (the run itself is a benchmark, not a test)."""

import pytest

from benchmarks import main


def test_cameras_is_a_benchmark_subcommand_with_its_options(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["cameras", "--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for option in ("--seconds", "--seed", "--cluttered"):
        assert option in out


def test_cameras_refuses_a_sequence_too_short_for_the_delay_check(capsys):
    assert main(["cameras", "--seconds", "2"]) == 2
    err = capsys.readouterr().err
    assert "--seconds must be at least" in err and "\n" not in err.rstrip("\n")
