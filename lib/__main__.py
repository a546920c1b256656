"""``python -m lib <command>``: the one entry point.

Ctrl-C while the modules import (about 1.4 s: torch, cv2) prints one line and exits 130, like
Ctrl-C in a command. During the imports SIGINT only sets a flag: a KeyboardInterrupt raised
inside an extension's initialisation (torch's pybind11 code) can abort the process from C++
("terminate called after throwing ... error_already_set"), so it is never raised there. Once the
imports are done, Python's own handler is back and a flag that was set ends the process. After
an interrupt the process ends with ``os._exit`` once stdio is flushed (every ``finally`` has run
by then): CPython remembers a KeyboardInterrupt that went through an extension's
``PyRun_String`` and would otherwise end the process by SIGINT (-2) even though it was handled.
"""
import os
import signal
import sys

_interrupted = []


def _note_interrupt(signum, frame):
    _interrupted.append(signum)


previous = signal.signal(signal.SIGINT, _note_interrupt)
try:
    from lib.cli import main
except KeyboardInterrupt:  # raised by code that reads the signal itself (not expected)
    _interrupted.append(signal.SIGINT)
finally:
    signal.signal(signal.SIGINT, previous)
if _interrupted:
    code = 130
    print("interrupted", file=sys.stderr)
else:
    code = main()
if code in (130, 143):
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
sys.exit(code)
