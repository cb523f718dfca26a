"""``python -m jaxstrip``: the command line (see ``jaxstrip.cli``)."""

import sys

from .cli import main

sys.exit(main())
