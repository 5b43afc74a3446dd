"""``python -m relax.cli <command> ...`` is ``droplet-relax <command> ...``."""
import sys

from relax.cli import main

sys.exit(main())
