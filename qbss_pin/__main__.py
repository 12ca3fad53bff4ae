"""``python -m qbss_pin``: the ``qbss-pin`` command."""

from qbss_pin.cli import command

command()
