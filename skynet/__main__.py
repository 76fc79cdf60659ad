"""``python -m skynet`` is the ``skynet`` command."""

import sys

from skynet.cli import main

sys.exit(main())
