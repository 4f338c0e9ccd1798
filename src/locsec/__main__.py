"""``python -m locsec``: the same as the ``locsec`` command."""

import sys

from locsec.cli import main

sys.exit(main())
