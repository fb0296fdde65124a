"""``python -m groundstation.cli``: the same as ``quadgcs``."""

import sys

from . import main

sys.exit(main())
