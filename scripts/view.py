#!/usr/bin/env python3
"""Thin wrapper: see handpin/cli/view.py."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from handpin.cli.view import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
