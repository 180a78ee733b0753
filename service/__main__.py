"""``python -m service`` is the same as the ``aural-servo`` command."""

from service.cli import run

run()
