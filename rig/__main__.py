"""``python -m rig`` runs the command line."""

import sys

from rig.cli import main

sys.exit(main())
