"""Tracks: the JSON format of docs/REFERENCE.md (track format), smoothed into a periodic curve, and its geometry.

A track file is a JSON object with a closed ``centerline`` (points in metres along the red line,
the last joining the first) and the optional keys ``lane_width``, ``line_width``,
``border_width`` (m) and ``name``; other keys are ignored. The loader passes a periodic cubic
spline (chord-length parameter) through the points, resamples it every ``RESAMPLE_STEP`` of arc
length and rejects, with a one-line :class:`~lib.errors.TrackError` naming the file:

- a file that is not JSON, not an object, or whose centerline is not a list of at least 4
  finite ``[x, y]`` numbers (or has repeated consecutive points); non-positive widths;
- a curve that crosses itself, or whose lanes would overlap (two parts of the track closer
  than ``lane_width + border_width``);
- a curvature radius below ``MIN_RADIUS`` = 1.0 m: the car turns no tighter than
  ``WHEELBASE / tan(STEER_LIMIT)`` ≈ 0.92 m, and 1.0 m leaves a margin for tracking errors;
- lane edges that would cross themselves (``lane_width / 2 + border_width`` ≥ the radius);
- what the simulator cannot hold: a file over :data:`MAX_FILE_BYTES` (1 MB), JSON nested deeper
  than Python parses or with integers too large for a float; more than :data:`MAX_POINTS`
  (10 000) points; a coordinate beyond ±:data:`MAX_COORD` (1 km); a centerline longer than
  :data:`MAX_LENGTH` (2 km); widths over :data:`MAX_WIDTH` (5 m); a floor texture (the track's
  bounding box plus lanes and margin, at 5 mm/px) whose camera would take more than
  ``lib.sim.texture.TEXTURE_BUDGET_BYTES`` (512 MiB) - all checked before anything is smoothed
  or allocated.

Arc length ``s`` is periodic (any real s is taken modulo ``length``); ``offset`` > 0 is left of
the tangent; curvature > 0 turns left.
"""
from __future__ import annotations

import functools
import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np

from lib import config
from lib.errors import TrackError
from lib.sim.segments import centerline_from_segments  # noqa: F401 - re-exported
from lib.sim.texture import TEXTURE_BUDGET_BYTES, TEXTURE_BYTES_PER_PX, texture_bytes

DEFAULTS = {"lane_width": 0.9, "line_width": 0.05, "border_width": 0.04}
"""Default tape geometry of docs/REFERENCE.md (track format), m."""
RESAMPLE_STEP = 0.01
"""Target spacing of the dense resampled centreline, m."""
CAR_MIN_RADIUS = config.WHEELBASE / math.tan(config.STEER_LIMIT)
"""Tightest turn of the car at full steering, m (≈ 0.92)."""
MIN_RADIUS = 1.0
"""Smallest curvature radius a track may have, m (the car's limit plus a margin)."""
MAX_FILE_BYTES = 1_000_000
"""Largest track file, bytes (10 000 points take ≈ 0.4 MB)."""
MAX_POINTS = 10_000
"""Most centerline points of a track."""
MAX_COORD = 1000.0
"""Largest |x| or |y| of a centerline point, m."""
MAX_LENGTH = 2000.0
"""Longest centerline (its polygon through the points), m; a track within the texture budget is
far shorter (< 500 m), this bounds the smoothing's work before the budget is checked."""
MAX_WIDTH = 5.0
"""Widest lane, line or border, m."""
TRACKS_DIR = Path(__file__).resolve().parent / "tracks"
"""Folder of the built-in tracks (``<name>.json``)."""
BUILTIN_TRACKS = {p.stem: p for p in sorted(TRACKS_DIR.glob("*.json"))}
"""Built-in track files by name ("paper", "oval", "kidney")."""


def _wrap(angle):
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


class Track:
    """A closed track: the smoothed centreline, densely resampled, and its tape widths.

    ``Track(points, ...)`` smooths and validates ``points`` ((n, 2) m); ``source`` names the file
    (or object) in error messages. Arrays: ``xy`` (K, 2) m, ``s`` (K,) m, ``headings`` (K,) rad
    (unwrapped), ``curvatures`` (K,) 1/m, ``normals`` (K, 2) unit vectors to the left.
    """

    def __init__(self, points, *, name: str = "track", lane_width: float = DEFAULTS["lane_width"],
                 line_width: float = DEFAULTS["line_width"],
                 border_width: float = DEFAULTS["border_width"], source: str = "<track>"):
        self.name, self.source = str(name), str(source)
        self.lane_width, self.line_width, self.border_width = (
            _to_float(v, k, self.source) for v, k in ((lane_width, "lane_width"),
                                                       (line_width, "line_width"),
                                                       (border_width, "border_width")))
        pts = _check_points(points, self.source)
        _check_widths(self.lane_width, self.line_width, self.border_width, self.source)
        _check_size(pts, self.lane_width, self.border_width, self.source)
        self.points = pts
        """The control points as given, (n, 2) m."""
        digest = json.dumps([np.round(pts, 6).tolist(), self.lane_width, self.line_width,
                             self.border_width]).encode()
        self.key = hashlib.sha1(digest).hexdigest()[:16]
        """Identifies the geometry (shared by a reversed copy); used to cache textures."""
        xy, headings, kappa = _smooth(pts)
        self._set_dense(xy, headings, kappa)
        self._validate()

    # ----------------------------------------------------------------------------------------
    def _set_dense(self, xy: np.ndarray, headings: np.ndarray, kappa: np.ndarray) -> None:
        """Store the dense arrays and derived lookups (xy (K, 2) equally spaced in arc length)."""
        from scipy.spatial import cKDTree

        k = len(xy)
        seg = np.linalg.norm(np.diff(np.vstack([xy, xy[:1]]), axis=0), axis=1)
        self.length = float(seg.sum())
        """Arc length of one lap, m."""
        self.ds = self.length / k
        """Spacing of the dense samples, m."""
        self.xy = np.ascontiguousarray(xy, dtype=np.float64)
        self.s = np.arange(k) * self.ds
        self.headings = headings
        self.curvatures = kappa
        self.tangents = np.stack([np.cos(headings), np.sin(headings)], axis=1)
        self.normals = np.stack([-self.tangents[:, 1], self.tangents[:, 0]], axis=1)
        area = 0.5 * float(np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1]))
        self.orientation = 1 if area > 0 else -1
        """+1 if the points run counter-clockwise, else -1."""
        self.min_radius = 1.0 / max(float(np.max(np.abs(kappa))), 1e-9)
        """Smallest curvature radius of the smoothed curve, m."""
        self.bounds = (*xy.min(axis=0), *xy.max(axis=0))
        """(xmin, ymin, xmax, ymax) of the centreline, m."""
        h_end = headings[-1] + _wrap(headings[0] - headings[-1])
        self._s_ext = np.append(self.s, self.length)
        self._h_ext = np.append(headings, h_end)
        self._xy_ext = np.vstack([xy, xy[:1]])
        self._k_ext = np.append(kappa, kappa[0])
        self._tree = cKDTree(self.xy)
        half = int(math.ceil(0.6 / self.ds))  # local search window of project(hint=...), ±0.6 m
        self._window = np.arange(-half, half + 1)

    def _fail(self, message: str) -> None:
        raise TrackError(f"{self.source}: {message}")

    def _validate(self) -> None:
        """Reject a self-crossing, too tight or self-overlapping curve."""
        from scipy.spatial import cKDTree

        xy, k = self.xy, len(self.xy)
        # self-crossing: candidate segment pairs within two samples of each other
        pairs = cKDTree(xy).query_pairs(2.5 * self.ds, output_type="ndarray")
        if len(pairs):
            i, j = pairs[:, 0], pairs[:, 1]
            sep = np.minimum(np.abs(i - j), k - np.abs(i - j))
            i, j = i[sep > 2], j[sep > 2]
            a, b = xy[i], xy[(i + 1) % k]
            c, d = xy[j], xy[(j + 1) % k]

            def cross(o, p, q):
                return (p[:, 0] - o[:, 0]) * (q[:, 1] - o[:, 1]) - (p[:, 1] - o[:, 1]) * (q[:, 0] - o[:, 0])

            hit = (cross(a, b, c) * cross(a, b, d) < 0) & (cross(c, d, a) * cross(c, d, b) < 0)
            if hit.any():
                x, y = a[np.argmax(hit)]
                self._fail(f"the centerline crosses itself near ({x:.2f}, {y:.2f}) m")
        if self.min_radius < MIN_RADIUS:
            i = int(np.argmax(np.abs(self.curvatures)))
            self._fail(f"curvature radius {self.min_radius:.2f} m near ({xy[i, 0]:.2f}, {xy[i, 1]:.2f}) m "
                       f"is below the {MIN_RADIUS:.2f} m minimum (the car turns no tighter than "
                       f"{CAR_MIN_RADIUS:.2f} m)")
        reach = self.lane_width / 2 + self.border_width
        if reach >= self.min_radius:
            self._fail(f"lane edges cross themselves: half the lane width plus the border "
                       f"({reach:.2f} m) reaches the smallest radius ({self.min_radius:.2f} m)")
        # overlap: two parts of the track closer than a lane, far apart along the curve
        step = max(1, int(round(0.05 / self.ds)))
        sub = xy[::step]
        gap = self.lane_width + self.border_width
        pairs = cKDTree(sub).query_pairs(gap, output_type="ndarray")
        if len(pairs):
            ds = np.abs(pairs[:, 0] - pairs[:, 1]) * step * self.ds
            ds = np.minimum(ds, self.length - ds)
            far = pairs[ds > 0.5 * math.pi * gap]
            if len(far):
                dist = np.linalg.norm(sub[far[:, 0]] - sub[far[:, 1]], axis=1)
                m = int(np.argmin(dist))
                x, y = sub[far[m, 0]]
                self._fail(f"the track comes within {dist[m]:.2f} m of itself near ({x:.2f}, {y:.2f}) m: "
                           f"lanes {self.lane_width:.2f} m wide would overlap")

    # ----------------------------------------------------------------------------------------
    def __repr__(self) -> str:
        return (f"Track({self.name!r}, length={self.length:.2f} m, min_radius={self.min_radius:.2f} m, "
                f"{'ccw' if self.orientation > 0 else 'cw'}, lane={self.lane_width:.2f} m)")

    def point(self, s):
        """Centreline position at arc length ``s`` (scalar or array, m) -> (x, y) m."""
        sm = np.mod(s, self.length)
        x = np.interp(sm, self._s_ext, self._xy_ext[:, 0])
        y = np.interp(sm, self._s_ext, self._xy_ext[:, 1])
        return (float(x), float(y)) if np.ndim(s) == 0 else (x, y)

    def heading(self, s):
        """Tangent direction at ``s`` (m) -> rad in [-pi, pi)."""
        h = _wrap(np.interp(np.mod(s, self.length), self._s_ext, self._h_ext))
        return float(h) if np.ndim(s) == 0 else h

    def curvature(self, s):
        """Signed curvature at ``s`` (m) -> 1/m (> 0 turns left)."""
        k = np.interp(np.mod(s, self.length), self._s_ext, self._k_ext)
        return float(k) if np.ndim(s) == 0 else k

    def pose(self, s: float, offset: float = 0.0) -> tuple[float, float, float]:
        """(x, y, heading) of the point ``offset`` m left of the centreline at arc length ``s``."""
        x, y = self.point(s)
        h = self.heading(s)
        return x - offset * math.sin(h), y + offset * math.cos(h), h

    def project(self, x: float, y: float, hint: float | None = None) -> tuple[float, float]:
        """Nearest centreline point to (x, y) m -> (s, offset) m; offset > 0 = left of the tangent.

        ``hint``: an arc length near the answer (e.g. the previous step's s); the search then
        looks only ±0.6 m around it, falling back to the whole track when the nearest point
        lies on the window's edge.
        """
        i = -1
        if hint is not None:
            k = len(self.xy)
            idx = (self._window + int(round((hint % self.length) / self.ds))) % k
            d = self.xy[idx]
            j = int(np.argmin((d[:, 0] - x) ** 2 + (d[:, 1] - y) ** 2))
            if 1 < j < len(idx) - 2:
                i = int(idx[j])
        if i < 0:
            i = int(self._tree.query((x, y))[1])
        px, py = self.xy[i]
        tx, ty = self.tangents[i]
        dx, dy = x - px, y - py
        along = min(max(dx * tx + dy * ty, -self.ds), self.ds)
        return float((self.s[i] + along) % self.length), float(tx * dy - ty * dx)

    def project_many(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised :meth:`project` for arrays ``x``, ``y`` (N,) m -> (s, offset), each (N,) m."""
        p = np.stack([np.asarray(x, float).ravel(), np.asarray(y, float).ravel()], axis=1)
        i = self._tree.query(p)[1]
        d = p - self.xy[i]
        t = self.tangents[i]
        along = np.clip(np.sum(d * t, axis=1), -self.ds, self.ds)
        off = t[:, 0] * d[:, 1] - t[:, 1] * d[:, 0]
        return np.mod(self.s[i] + along, self.length), off

    def offset_curve(self, offset: float) -> np.ndarray:
        """The curve ``offset`` m left of the centreline, (K, 2) m (e.g. the lane edges)."""
        return self.xy + offset * self.normals

    def with_line_width(self, width_m: float) -> "Track":
        """This track with its red centre tape ``width_m`` wide (lane and borders unchanged; a
        new geometry key, so a new floor texture)."""
        return Track(self.points, name=self.name, lane_width=self.lane_width, line_width=width_m,
                     border_width=self.border_width, source=f"{self.source} (tape {width_m:g} m)")

    def reversed(self) -> "Track":
        """The same track driven the other way (s = 0 at the same point)."""
        rev = object.__new__(Track)
        rev.__dict__.update({k: v for k, v in self.__dict__.items() if not k.startswith("_")})
        rev.points = np.roll(self.points[::-1], 1, axis=0)  # still starting at the first point
        order = np.roll(np.arange(len(self.xy))[::-1], 1)
        rev._set_dense(self.xy[order], np.unwrap(self.headings[order] + np.pi), -self.curvatures[order])
        return rev

    def to_dict(self) -> dict:
        """The track as a JSON-able dict of the file format (control points, widths, name)."""
        return {"name": self.name, "centerline": np.round(self.points, 6).tolist(),
                "lane_width": self.lane_width, "line_width": self.line_width,
                "border_width": self.border_width}


# --------------------------------------------------------------------------------------------
def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _show(v) -> str:
    """``v`` as JSON for an error message, at most 40 characters (huge ints included)."""
    try:
        text = json.dumps(v, default=str)
    except (ValueError, RecursionError):
        text = "<a value too large to print>"
    return text if len(text) <= 40 else text[:37] + "..."


def _to_float(v, what: str, source: str) -> float:
    """``float(v)``, or a TrackError for a value no float holds (e.g. a 400-digit integer)."""
    try:
        return float(v)
    except (OverflowError, TypeError, ValueError):
        raise TrackError(f"{source}: {what} is not a finite number: {_show(v)}") from None


def _check_points(points, source: str) -> np.ndarray:
    """The centreline as an (n, 2) float array (closing duplicate dropped), or TrackError."""
    if isinstance(points, np.ndarray):
        points = points.tolist()
    if not isinstance(points, (list, tuple)):
        raise TrackError(f"{source}: 'centerline' must be a list of [x, y] points, "
                         f"not {type(points).__name__}")
    if len(points) > MAX_POINTS:
        raise TrackError(f"{source}: {len(points)} centerline points, over the {MAX_POINTS} maximum")
    for n, p in enumerate(points):
        if not (isinstance(p, (list, tuple)) and len(p) == 2 and all(_is_number(v) for v in p)):
            raise TrackError(f"{source}: centerline point {n} is not an [x, y] pair of numbers: "
                             f"{_show(p)}")
        xy = [_to_float(v, f"centerline point {n}", source) for v in p]
        if not all(math.isfinite(v) for v in xy):
            raise TrackError(f"{source}: centerline point {n} is not finite: {_show(p)}")
        if not all(abs(v) <= MAX_COORD for v in xy):
            raise TrackError(f"{source}: centerline point {n} {_show(p)} lies beyond the "
                             f"±{MAX_COORD:g} m coordinate range")
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) > 1 and np.allclose(pts[0], pts[-1], rtol=0, atol=1e-9):
        pts = pts[:-1]  # an explicitly closed loop
    if len(pts) < 4:
        raise TrackError(f"{source}: the centerline needs at least 4 distinct points, got {len(pts)}")
    step = np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1)
    if step.min() < 1e-6:
        n = int(np.argmin(step))
        raise TrackError(f"{source}: centerline points {n} and {(n + 1) % len(pts)} coincide")
    return pts


def _check_widths(lane: float, line: float, border: float, source: str) -> None:
    for key, v in (("lane_width", lane), ("line_width", line), ("border_width", border)):
        if not (math.isfinite(v) and v > 0):
            raise TrackError(f"{source}: {key} must be a positive number of metres, got {v}")
        if v > MAX_WIDTH:
            raise TrackError(f"{source}: {key} {v:g} m is over the {MAX_WIDTH:g} m maximum")
    if line >= lane / 2 or border >= lane / 2:
        raise TrackError(f"{source}: line_width {line} m and border_width {border} m must be "
                         f"less than half the lane_width {lane} m")


def _check_size(pts: np.ndarray, lane: float, border: float, source: str) -> None:
    """Refuse a centerline too long to smooth or whose floor texture would exceed the memory
    budget (from the points' bounding box, before anything is allocated)."""
    length = float(np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1).sum())
    if length > MAX_LENGTH:
        raise TrackError(f"{source}: the centerline is {length:.0f} m long, over the "
                         f"{MAX_LENGTH:g} m maximum")
    bounds = (*pts.min(axis=0), *pts.max(axis=0))
    need = texture_bytes(bounds, lane, border)
    if need > TEXTURE_BUDGET_BYTES:
        w, h = bounds[2] - bounds[0], bounds[3] - bounds[1]
        raise TrackError(f"{source}: a {w:.1f} x {h:.1f} m track needs a floor texture of "
                         f"≈ {need / 2**20:.0f} MiB ({TEXTURE_BYTES_PER_PX} B/px at 5 mm/px), over "
                         f"the {TEXTURE_BUDGET_BYTES / 2**20:.0f} MiB budget")


def _smooth(pts: np.ndarray, step: float = RESAMPLE_STEP):
    """Periodic cubic spline through ``pts`` resampled every ~``step`` m -> (xy, headings, kappa)."""
    from scipy.interpolate import CubicSpline

    closed = np.vstack([pts, pts[:1]])
    u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    spline = CubicSpline(u, closed, bc_type="periodic", axis=0)
    uf = np.linspace(0.0, u[-1], max(int(u[-1] / 0.002), 50 * len(pts)) + 1)
    pf = spline(uf)
    sf = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pf, axis=0), axis=1))])
    k = max(int(round(sf[-1] / step)), 64)
    uk = np.interp(np.arange(k) * (sf[-1] / k), sf, uf)
    xy, d1, d2 = spline(uk), spline(uk, 1), spline(uk, 2)
    speed = np.hypot(d1[:, 0], d1[:, 1])
    kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.maximum(speed, 1e-12) ** 3
    headings = np.unwrap(np.arctan2(d1[:, 1], d1[:, 0]))
    return xy, headings, kappa


def track_from_dict(data, source: str = "<dict>") -> Track:
    """A :class:`Track` from a parsed track file (a dict), validating every key."""
    if not isinstance(data, dict):
        raise TrackError(f"{source}: a track file must hold a JSON object, not {type(data).__name__}")
    if "centerline" not in data:
        raise TrackError(f"{source}: missing the required key 'centerline'")
    kwargs = {}
    for key, default in DEFAULTS.items():
        v = data.get(key, default)
        if not _is_number(v):
            raise TrackError(f"{source}: {key} must be a number of metres, got {_show(v)}")
        kwargs[key] = _to_float(v, key, source)
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise TrackError(f"{source}: 'name' must be a non-empty string")
    return Track(data["centerline"], name=name, source=source, **kwargs)


def read_track_file(path: str | os.PathLike) -> Track:
    """Load and validate the track file at ``path``."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
        if len(raw) > MAX_FILE_BYTES:
            raise TrackError(f"{path}: over the {MAX_FILE_BYTES} byte maximum of a track file")
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise TrackError(f"{path}: not a text (UTF-8 JSON) file") from None
    except OSError as exc:
        raise TrackError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise TrackError(f"{path}: not JSON ({exc.msg}, line {exc.lineno} column {exc.colno})") from None
    except RecursionError:
        raise TrackError(f"{path}: JSON nested too deeply") from None
    except ValueError as exc:       # e.g. an integer of more than 4300 digits
        raise TrackError(f"{path}: not a usable JSON file ({str(exc).splitlines()[0][:80]})") from None
    return track_from_dict(data, source=str(path))


@functools.lru_cache(maxsize=None)
def _builtin(name: str) -> Track:
    return read_track_file(BUILTIN_TRACKS[name])


def load_track(track: "str | os.PathLike | Track") -> Track:
    """A built-in track by name, a track file by path, or a :class:`Track` unchanged."""
    if isinstance(track, Track):
        return track
    text = os.fspath(track)
    if text in BUILTIN_TRACKS:
        return _builtin(text)
    path = Path(text).expanduser()
    if not path.is_file():
        raise TrackError(f"{text}: no such track file, and not a built-in track "
                         f"(built-in: {', '.join(BUILTIN_TRACKS)})")
    return read_track_file(path)
