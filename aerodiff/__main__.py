"""``python -m aerodiff``: the same as the ``aerodiff`` command."""

import sys

from .cli import main

sys.exit(main())
