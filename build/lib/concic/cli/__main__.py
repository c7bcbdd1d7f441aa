"""``python -m concic.cli``: the same as the ``concic`` command."""

import sys

from concic.cli import main

sys.exit(main())
