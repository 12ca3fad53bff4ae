"""Suite-wide settings: every ``qbss-pin`` process a test starts runs on its own.

A ``qbss-pin serve`` that a developer left running for this installation would otherwise
run those commands in its own process tree (``tests/test_listening.py`` reads the command's
tree, for one); ``tests/test_serve.py`` starts its own server in a private runtime folder
and clears this setting for the commands it sends there.
"""

from __future__ import annotations

import os

from qbss_pin.cli.resident_client import NO_SERVER_ENV

os.environ[NO_SERVER_ENV] = "1"
