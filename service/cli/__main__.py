"""``python -m service.cli``: the same as the ``hbim-symmetry`` command."""

from service.cli import entry

entry()
