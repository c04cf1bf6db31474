"""``python -m correspondence``: see :mod:`correspondence.cli`."""

import sys

from correspondence.cli import main

sys.exit(main())
