"""``python -m qbss_pin.cli``: the ``qbss-pin`` command."""

from qbss_pin.cli import command

command()
