"""``python -m imusim``: the same as the ``imusim`` command."""

from .console import run

run()
