"""``python -m service.cli``: the same as the ``hbim-symmetry`` command."""

import sys

from service.cli import main

sys.exit(main())
