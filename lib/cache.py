"""Content-keyed JSON caches: one helper for every result the project keeps between runs.

A cache is a JSON file holding ``{"tag": ..., "entries": {key: value}}``. ``tag`` (any JSON
value) ties the whole file to something outside it — the digest of the checkpoint it describes,
or the full spec of the data sets a manifest lists, kept readable — and a file with another tag
reads as empty. Keys come from :func:`content_key` over everything that decides a
value. A missing, truncated or otherwise damaged file is a miss, never an error, and every
write is atomic (:func:`lib.io.atomic_write`), so a crash never leaves half a cache.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

from lib import config
from lib.io import atomic_write

STATS: dict[str, dict[str, int]] = {}
"""Hits and misses per cache kind in this process: ``{kind: {"hits": n, "misses": n}}``."""


def content_key(*parts, length: int = 16) -> str:
    """A stable hex key of JSON-serialisable ``parts`` (dicts are sorted by key)."""
    text = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:length]


def code_version(parts) -> str:
    """A hash of the ``.py`` and ``.json`` sources under ``lib/<part>`` for each part
    (a folder or a file): what makes a cached result stale when the code behind it changes."""
    h = hashlib.sha1()
    for part in parts:
        root = config.ROOT / "lib" / part
        for path in sorted(root.rglob("*")) if root.is_dir() else [root]:
            if path.suffix in (".py", ".json") and path.is_file():
                h.update(path.read_bytes())
    return h.hexdigest()[:12]


def count(kind: str, hit: bool, n: int = 1) -> None:
    """Count ``n`` hits (or misses) of the cache ``kind`` in :data:`STATS`."""
    slot = STATS.setdefault(kind, {"hits": 0, "misses": 0})
    slot["hits" if hit else "misses"] += n


class JsonCache:
    """``{key: JSON value}`` in one file, tied to ``tag``; a damaged file or another tag is empty.

    >>> store = JsonCache(path, tag=file_digest(checkpoint))
    >>> store.get(key) is None            # a miss
    >>> store.put({key: {"mse": 1e-3}})   # merged into the file atomically
    """

    def __init__(self, path, tag=""):
        self.path = Path(path)
        self.tag = json.loads(json.dumps(tag))   # as it reads back from the file

    def entries(self) -> dict:
        """Every stored entry (an empty dict for a missing, damaged or other-tag file)."""
        try:
            data = json.loads(self.path.read_text())
        except (OSError, ValueError):
            return {}
        if not isinstance(data, dict) or data.get("tag") != self.tag:
            return {}
        entries = data.get("entries")
        return entries if isinstance(entries, dict) else {}

    def get(self, key: str, default=None):
        """The entry under ``key``, or ``default``."""
        return self.entries().get(key, default)

    def put(self, new: dict) -> None:
        """Merge ``new`` entries into the file (atomic write)."""
        merged = {**self.entries(), **new}
        atomic_write(self.path, json.dumps({"tag": self.tag, "entries": merged}, indent=1))

    def replace(self, entries: dict) -> None:
        """Write exactly ``entries`` (dropping whatever the file held)."""
        atomic_write(self.path, json.dumps({"tag": self.tag, "entries": entries}, indent=1))
