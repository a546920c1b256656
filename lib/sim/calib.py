"""The renderer's calibration: camera geometry and appearance fitted on the authors' real frames.

``lib/sim/calibration.json`` (numbers only, written by ``python -m lib calibrate``, i.e.
:func:`lib.study.calibration.build_calibration`, from the two training folders) holds the fitted
values with their evidence; :func:`load_calibration` turns it into the :class:`Calibration` the
camera (lib.sim.camera), the floor texture (lib.sim.texture) and the lighting (lib.sim.lighting)
read. What the file cannot identify stays a prior, and says so:

- height: the stereo fit (``camera.height_m``; the ZED baseline is the scale anchor);
- horizon rows: the left lens is kept level (principal point row 180). The fit's two
  estimates of its absolute pitch disagree (border vanishing rows ≈ 178, level; the stereo
  tape fit ≈ 152, 4.6° down), and the border lines, which the tape's blur does not bias, agree
  with level. The right lens's horizon is lower by the difference of the two lenses' border
  vanishing rows (≈ 20.7 px; the stereo fit gives 13.7): every method puts it 10-30 px lower,
  the most solid finding. It is modelled as the right lens's principal point row;
- fx: a prior (the ZED spec), not identifiable from floor lines (``camera.fx_px.prior``);
- tape, floor and glare: per lens, from the real frames' statistics (lib.study.realstats);
- the tape's sheen (``tape_sheen``): per lens the Fresnel scale and the mirrored grey that pale
  the far tape, and the tape's own colour before it (lib.sim.sheen, lib.study.tape_sheen).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

from lib.errors import ConfigError
from lib.sim.sheen import check_sheen

PATH = Path(__file__).with_name("calibration.json")
"""The committed calibration file."""
SCHEMA = "racecar-il calibration 1"
"""The file's schema tag."""
LEVEL_ROW = 180.0
"""Principal point row of a level 640x360 ZED frame, px (the left lens's, see the module doc)."""
LENSES = ("left", "right")


@dataclass(frozen=True)
class CameraGeometry:
    """The stereo camera's pinhole geometry (640x360 px, lengths in m, pitch in rad, + = down).

    Each lens has its own principal point row (``cy_left``, ``cy_right``); the horizon of a lens
    is at row ``cy − fy·tan(pitch)``."""

    height: float = 0.234
    fx: float = 350.0
    fy: float = 350.0
    cx: float = 320.0
    cy_left: float = LEVEL_ROW
    cy_right: float = LEVEL_ROW
    pitch: float = 0.0

    def cy(self, lens: str) -> float:
        """Principal point row of ``lens``, px."""
        return self.cy_left if lens == "left" else self.cy_right

    def horizon_row(self, lens: str) -> float:
        """Image row of the horizon in ``lens``, px."""
        return self.cy(lens) - self.fy * math.tan(self.pitch)


@dataclass(frozen=True)
class LensLook:
    """The real frames' appearance through one lens (224x224 crops, OpenCV HSV units)."""

    tape_hue: float           # unwrapped hue (180+ = hue 0+), mean
    tape_hue_sd: float
    tape_sat: float
    tape_sat_sd: float
    tape_val: float
    tape_val_sd: float
    tape_share_in_window: float   # share of the tape's core inside the authors' HSV window
    floor_val: float          # per-frame mean V of the floor band, mean over frames
    floor_frame_sd: float     # sd of that per-frame mean over frames
    floor_within_std: float   # within-frame V std of the floor band, mean over frames
    floor_sat: float
    floor_bgr: tuple
    glare_probability: float  # share of frames with a glare blob >= 20 crop px
    glare_blobs: float        # glare blobs (>= 3 crop px) per frame
    glare_p90: float          # blob area p90, crop px (mean of the two runs)
    glare_p99: float
    sheen_k: float = 0.0      # the tape's mirrored share k (1 - sin a)^5 (0: no sheen), lib.sim.sheen
    sheen_g: float = 0.0      # the grey the tape mirrors, V 0-255
    tape_sat_seen: float | None = None   # the real tape's mean S and V as seen (with its sheen);
    tape_val_seen: float | None = None   # None: tape_sat / tape_val


@dataclass(frozen=True)
class Calibration:
    """Geometry and per-lens appearance; ``source`` names the file."""

    geometry: CameraGeometry
    look: dict = field(default_factory=dict)   # lens -> LensLook
    jpeg_quality: int = 85
    source: str = ""


def _look(doc: dict, lens: str) -> LensLook:
    """A lens's look; with a ``tape_sheen`` section the tape is painted in its fitted own colour
    (``base_sat``, ``base_val``: the colour before the sheen mixes it) and mixed by ``k``, ``g``."""
    t, f, g = doc["tape"][lens], doc["floor"][lens], doc["glare"][lens]
    areas = list(g["blob_area_crop_px"].values())
    sheen = doc.get("tape_sheen", {}).get(lens)
    sat, val = (t["sat"]["mean"], t["val"]["mean"]) if sheen is None else (sheen["base_sat"], sheen["base_val"])
    k, grey = (0.0, 0.0) if sheen is None else check_sheen(sheen["k"], sheen["g"])
    return LensLook(
        tape_hue=t["hue_unwrapped"]["mean"], tape_hue_sd=t["hue_unwrapped"]["sd"],
        tape_sat=sat, tape_sat_sd=t["sat"]["sd"], tape_val=val, tape_val_sd=t["val"]["sd"],
        tape_share_in_window=t["share_in_authors_window_core"], floor_val=f["mean_val"],
        floor_frame_sd=f["per_frame_mean_val_sd"], floor_within_std=f["within_frame_std_val"],
        floor_sat=f["sat_mean"], floor_bgr=tuple(float(v) for v in f["bgr_mean"]),
        glare_probability=g["probability"], glare_blobs=g["blobs_per_frame"],
        glare_p90=sum(a["p90"] for a in areas) / len(areas), glare_p99=sum(a["p99"] for a in areas) / len(areas),
        sheen_k=k, sheen_g=grey, tape_sat_seen=t["sat"]["mean"], tape_val_seen=t["val"]["mean"])


def geometry_from(doc: dict) -> CameraGeometry:
    """The renderer's geometry from a calibration document (see the module doc)."""
    cam = doc["camera"]
    bvr = {lens: cam["horizon_row"][lens].get("border_vanishing_row") or {} for lens in LENSES}
    drop = 0.0
    if bvr["left"].get("median") is not None and bvr["right"].get("median") is not None:
        drop = float(bvr["right"]["median"] - bvr["left"]["median"])
    else:   # no border lines: the stereo fit's difference
        drop = float(cam["horizon_row"]["right"]["value"] - cam["horizon_row"]["left"]["value"])
    fx = float(cam["fx_px"]["value"])
    return CameraGeometry(height=float(cam["height_m"]["value"]), fx=fx, fy=fx, cx=320.0,
                          cy_left=LEVEL_ROW, cy_right=LEVEL_ROW + drop, pitch=0.0)


def parse_calibration(doc: dict, source: str = "") -> Calibration:
    """A :class:`Calibration` from a calibration document (the JSON file's content)."""
    if doc.get("schema") != SCHEMA:
        raise ConfigError(f"{source or 'calibration'}: schema {doc.get('schema')!r}, expected {SCHEMA!r}")
    try:
        return Calibration(geometry_from(doc), {lens: _look(doc, lens) for lens in LENSES},
                           int(doc.get("jpeg", {}).get("quality", 85)), source)
    except (KeyError, TypeError, ZeroDivisionError) as exc:
        raise ConfigError(f"{source or 'calibration'}: missing or malformed field ({exc})") from None


@lru_cache(maxsize=4)
def _load(path: str) -> Calibration:
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{p}: cannot read the calibration ({exc})") from None
    return parse_calibration(doc, str(p))


def load_calibration(path=None) -> Calibration:
    """The calibration in ``path`` (default: the committed lib/sim/calibration.json), cached."""
    return _load(str(Path(path) if path is not None else PATH))


def without_sheen(calibration: Calibration) -> Calibration:
    """``calibration`` with the tape's sheen undone in both lenses: no mixing, and the tape
    painted in the real tape's mean colour as seen (as the renderer did before the sheen)."""
    from dataclasses import replace

    def plain(look: LensLook) -> LensLook:
        sat = look.tape_sat if look.tape_sat_seen is None else look.tape_sat_seen
        val = look.tape_val if look.tape_val_seen is None else look.tape_val_seen
        return replace(look, sheen_k=0.0, tape_sat=sat, tape_val=val)
    return replace(calibration, look={lens: plain(look) for lens, look in calibration.look.items()},
                   source=f"{calibration.source} (no tape sheen)")


def lens_gains(lens: str, calibration=None) -> tuple:
    """BGR white-balance gains of ``lens`` relative to the left lens: the real floor BGR ratio,
    normalised to green = 1 (the right lens's darker floor comes from its lower horizon: it sees
    more of the far floor)."""
    look = (calibration or load_calibration()).look
    ratio = [r / l_ for r, l_ in zip(look[lens].floor_bgr, look["left"].floor_bgr)]
    return tuple(float(v / ratio[1]) for v in ratio)
