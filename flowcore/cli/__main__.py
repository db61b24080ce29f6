"""``python -m flowcore.cli ARGS``: the ``flow`` command, where its entry point is not installed (a supervisor's
groups, the tests)."""

import sys

from flowcore.cli import main

sys.exit(main())
