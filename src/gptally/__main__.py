"""``python -m gptally`` runs the command line."""

import sys

from gptally.cli import main

sys.exit(main())
