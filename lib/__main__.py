"""``python -m lib <command>``: the one entry point."""
import sys

from lib.cli import main

sys.exit(main())
