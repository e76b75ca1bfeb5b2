"""python -m reports.study"""

import sys

from reports.study.cli import cli

sys.exit(cli())
