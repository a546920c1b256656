"""Progress bars: tqdm's text bar, calmer when stderr is not a terminal (notebooks, CI logs)."""
from __future__ import annotations

import sys

from tqdm import tqdm as _tqdm


def interactive() -> bool:
    """True when stderr is a terminal (bars may redraw often and nest)."""
    return bool(getattr(sys.stderr, "isatty", lambda: False)())


def tqdm(*args, nested: bool = False, **kwargs):
    """A tqdm bar; off the terminal it redraws at most every 5 s, and ``nested`` bars are off."""
    if not interactive():
        kwargs.setdefault("mininterval", 5.0)
        if nested:
            kwargs["disable"] = True
    return _tqdm(*args, **kwargs)


tqdm.write = _tqdm.write  # print without breaking an active bar, as tqdm.write does
