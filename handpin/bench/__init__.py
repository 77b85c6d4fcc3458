"""The benchmarks behind ``scripts/benchmark.py``: each module is one subcommand (``add_arguments``, ``run``)."""
