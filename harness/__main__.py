"""``python -m harness``: the same command line as ``harness`` (:mod:`harness.cli`)."""

import sys

from harness.cli import main

sys.exit(main())
