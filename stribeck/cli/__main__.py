"""``python -m stribeck.cli``: the same as the ``stribeck`` command."""

import sys

from stribeck.cli import main

sys.exit(main())
