"""``python -m concic``: the same as the ``concic`` command."""

import sys

from concic.cli import main

sys.exit(main())
