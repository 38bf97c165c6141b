"""``python -m wamt.cli``, the same as the ``wamt`` command."""

import sys

from . import main

sys.exit(main())
