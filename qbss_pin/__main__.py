"""``python -m qbss_pin``: the ``qbss-pin`` command."""

import sys

from qbss_pin.cli import main

sys.exit(main())
