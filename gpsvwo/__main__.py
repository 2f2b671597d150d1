"""``python -m gpsvwo`` runs the command line."""

import sys

from gpsvwo.cli import main

sys.exit(main())
