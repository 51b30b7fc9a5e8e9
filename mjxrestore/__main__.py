"""`python -m mjxrestore ...` runs the command-line interface (same as the `mjxrestore` script)."""

import sys

from mjxrestore.cli import main

sys.exit(main())
