"""``python -m app.cli``: the same as the ``mrs`` command."""

import sys

from . import main

sys.exit(main())
