#!/usr/bin/env python3
"""Thin wrapper: see benchmarks/__init__.py (the benchmarks run from a checkout, not from the installed package)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
