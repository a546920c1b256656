"""Pictures of closed-loop runs: the top-down map coloured by |CTE|, steering versus time, an animation."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from lib.io import atomic_path
from lib.sim import car as carmod


def draw_track(ax, track) -> None:
    """Draw the lane borders (black) and the red line of ``track`` on ``ax`` (axes in m)."""
    for side in (-1, 1):
        edge = track.offset_curve(side * track.lane_width / 2)
        edge = np.vstack([edge, edge[:1]])
        ax.plot(edge[:, 0], edge[:, 1], color="k", lw=1.0)
    line = np.vstack([track.xy, track.xy[:1]])
    ax.plot(line[:, 0], line[:, 1], color="red", lw=1.0, alpha=0.7)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def plot_map(result, ax=None, title: str | None = None, vmax: float | None = None):
    """Top-down map: the track and the car's centre coloured by |CTE| (m); returns the Figure."""
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 5))
    fig = ax.figure
    draw_track(ax, result.track)
    tr = result.trace
    pts = np.stack([tr["xc"], tr["yc"]], axis=1)
    err = np.abs(tr["cte"])
    segs = np.stack([pts[:-1], pts[1:]], axis=1)
    jump = np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1) < 0.5   # no line across a reset
    lc = LineCollection(segs[jump], cmap="viridis", linewidths=2.0)
    lc.set_array(err[1:][jump])
    lc.set_clim(0.0, vmax if vmax is not None else max(float(err.max()) if err.size else 0.0, 1e-3))
    ax.add_collection(lc)
    fig.colorbar(lc, ax=ax, label="|CTE| (m)", shrink=0.8)
    for t_ev, kind in result.events:
        i = int(np.searchsorted(tr["t"], t_ev))
        ax.plot(tr["xc"][i], tr["yc"][i], "x", color="magenta", ms=9, mew=2)
    ax.plot(tr["xc"][0], tr["yc"][0], "o", color="tab:green", ms=6, label="start")
    ax.legend(loc="upper right", fontsize=8)
    s = result.summary
    ax.set_title(title or f"{result.params.get('track')} {result.params.get('direction')} "
                 f"{result.params.get('speed')} m/s: {s['laps_completed']} laps, "
                 f"mean |CTE| {s['mean_abs_cte_m'] * 100:.1f} cm", fontsize=9)
    fig.tight_layout()
    return fig


def plot_steering(result, ax=None, title: str | None = None):
    """Steering command and actual wheel angle (rad) versus time (s); returns the Figure."""
    import matplotlib.pyplot as plt

    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 2.8))
    fig = ax.figure
    tr = result.trace
    ax.plot(tr["t"], tr["steer_cmd"], lw=1.0, label="command")
    ax.plot(tr["t"], tr["steer"], lw=1.0, label="actual")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("steering (rad)")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def _car_outline(x: float, y: float, yaw: float) -> np.ndarray:
    """The car's body rectangle (4, 2) m from its rear-axle pose."""
    c, s = np.cos(yaw), np.sin(yaw)
    back = -(carmod.LENGTH / 2 - carmod.B_REAR)
    front = back + carmod.LENGTH
    w = carmod.WIDTH / 2
    local = np.array([[back, -w], [front, -w], [front, w], [back, w]])
    return np.stack([x + c * local[:, 0] - s * local[:, 1], y + s * local[:, 0] + c * local[:, 1]], 1)


def animate_run(result, max_frames: int = 150, dpi: int = 60, fps: float | None = None):
    """FuncAnimation of a run: top-down view (and the kept camera frames, side by side).

    Uses ``result.frames`` (run_closed_loop(..., keep_frames=n)) when present, subsampled to at
    most ``max_frames`` frames; without kept frames only the top-down view is drawn.
    """
    import matplotlib.pyplot as plt
    from matplotlib import animation
    from matplotlib.patches import Polygon

    tr = result.trace
    if result.frames is not None:
        rows = result.frame_index
        pick = np.linspace(0, len(rows) - 1, min(max_frames, len(rows))).round().astype(int)
        pick = np.unique(pick)
        rows, images = rows[pick], result.frames[pick]
    else:
        n = len(tr["t"])
        rows, images = np.unique(np.linspace(0, n - 1, min(max_frames, n)).round().astype(int)), None
    ncol = 2 if images is not None else 1
    fig, axes = plt.subplots(1, ncol, figsize=(4.2 * ncol, 3.4), dpi=dpi, squeeze=False)
    ax_map = axes[0, 0]
    draw_track(ax_map, result.track)
    trail, = ax_map.plot([], [], color="tab:blue", lw=1.2)
    body = Polygon(_car_outline(tr["x"][0], tr["y"][0], tr["yaw"][0]), closed=True,
                   fc="tab:orange", ec="k")
    ax_map.add_patch(body)
    text = ax_map.set_title("", fontsize=8)
    im = None
    if images is not None:
        ax_cam = axes[0, 1]
        im = ax_cam.imshow(images[0][..., ::-1])
        ax_cam.set_axis_off()
        ax_cam.set_title("left lens", fontsize=8)
    fig.tight_layout()

    def update(j):
        r = rows[j]
        trail.set_data(tr["xc"][: r + 1], tr["yc"][: r + 1])
        body.set_xy(_car_outline(tr["x"][r], tr["y"][r], tr["yaw"][r]))
        text.set_text(f"t = {tr['t'][r]:.1f} s  CTE = {tr['cte'][r] * 100:+.1f} cm  "
                      f"steer = {tr['steer_cmd'][r]:+.2f} rad")
        out = [trail, body, text]
        if im is not None:
            im.set_data(images[j][..., ::-1])
            out.append(im)
        return out

    step_s = (tr["t"][rows[-1]] - tr["t"][rows[0]]) / max(len(rows) - 1, 1) if len(rows) > 1 else 0.04
    interval = 1000.0 / fps if fps else max(step_s * 1000.0, 40.0)
    anim = animation.FuncAnimation(fig, update, frames=len(rows), interval=interval, blit=False)
    plt.close(fig)
    return anim


def animation_html(anim) -> str:
    """The animation as self-contained HTML (JavaScript player, PNG frames; needs no ffmpeg).

    About 50 kB per frame at dpi 50: keep max_frames and dpi of :func:`animate_run` small.
    Notebooks use :func:`animation_gif` instead (a small GIF, no JavaScript or CDN needed).
    """
    return anim.to_jshtml()


def save_gif(anim, path, fps: float = 10.0) -> Path:
    """Write the animation as a GIF with Pillow (atomically); return the path."""
    from matplotlib.animation import PillowWriter

    path = Path(path)
    with atomic_path(path, ".gif") as tmp:
        anim.save(tmp, writer=PillowWriter(fps=fps))
    return path


def animation_gif(anim, path=None, fps: float = 10.0):
    """The animation as a GIF (Pillow) for inline display: ``IPython.display.Image`` (image/gif).

    Written with :func:`save_gif` (atomically) to ``path`` when given (kept), else to a
    temporary file that is removed afterwards. End a notebook cell with the returned object to
    show it. A GIF is far smaller than :func:`animation_html`'s JavaScript player.
    """
    import tempfile

    from IPython.display import Image

    if path is not None:
        data = save_gif(anim, path, fps=fps).read_bytes()
    else:
        with tempfile.TemporaryDirectory(prefix="racecar-gif-") as tmp:
            data = save_gif(anim, Path(tmp) / "animation.gif", fps=fps).read_bytes()
    return Image(data=data, format="gif")
