"""`python -m compare.cli ...`: the `compare` command."""

import sys

from compare.cli import main

sys.exit(main())
