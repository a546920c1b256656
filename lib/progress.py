"""Progress bars: tqdm's text bar, calmer when stderr is not a terminal (notebooks, CI logs).

``RACECAR_PROGRESS=0`` turns every bar off: the notebook runner and the tests set it, so an
executed notebook keeps no bar in its outputs. Off a terminal (a notebook opened by hand, a
log) bars redraw at most every 5 s and vanish when done (``leave=False``).
"""
from __future__ import annotations

import os
import sys

from tqdm import tqdm as _tqdm


PROGRESS_ENV = "RACECAR_PROGRESS"
"""Environment variable: "0" turns progress bars off (executed notebooks, tests)."""


def interactive() -> bool:
    """True when stderr is a terminal (bars may redraw often and nest)."""
    return bool(getattr(sys.stderr, "isatty", lambda: False)())


def tqdm(*args, nested: bool = False, **kwargs):
    """A tqdm bar; off the terminal it redraws at most every 5 s, vanishes when done, and
    ``nested`` bars are off; ``RACECAR_PROGRESS=0`` turns it off."""
    if os.environ.get(PROGRESS_ENV, "").strip() == "0":
        kwargs["disable"] = True
    elif not interactive():
        kwargs.setdefault("mininterval", 5.0)
        kwargs.setdefault("leave", False)
        if nested:
            kwargs["disable"] = True
    return _tqdm(*args, **kwargs)


tqdm.write = _tqdm.write  # print without breaking an active bar, as tqdm.write does
