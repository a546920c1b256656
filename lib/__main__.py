"""``python -m lib <command>``: the one entry point.

Ctrl-C while the modules import (about 1.4 s: torch, cv2) prints one line and exits 130, like
Ctrl-C in a command. After an interrupt the process ends with ``os._exit`` once stdio is
flushed (every ``finally`` has run by then): CPython remembers a KeyboardInterrupt that went
through an extension's ``PyRun_String`` (torch's imports) and would otherwise end the process
by SIGINT (-2) even though it was handled.
"""
import os
import sys

try:
    from lib.cli import main
except KeyboardInterrupt:
    code = 130
    print("interrupted", file=sys.stderr)
else:
    code = main()
if code in (130, 143):
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
sys.exit(code)
