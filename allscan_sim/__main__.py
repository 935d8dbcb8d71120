"""python -m allscan_sim: the allscan command."""

import sys

from .cli import main

sys.exit(main())
