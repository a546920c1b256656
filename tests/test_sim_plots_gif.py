"""lib.sim.plots.animation_gif: a closed-loop run's animation as a small inline GIF."""
from __future__ import annotations

import io

import matplotlib
import PIL.Image

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

from lib.control.pursuit import pure_pursuit  # noqa: E402
from lib.sim import plots  # noqa: E402
from lib.sim.track import load_track  # noqa: E402
from lib.sim.world import run_closed_loop  # noqa: E402


def _animation():
    track = load_track("oval")
    control = pure_pursuit(track)
    control.cameras = ("left",)
    r = run_closed_loop(control, track, max_time_s=2.0, keep_frames=5)  # every 5th frame
    assert r.frames is not None and len(r.frames) > 5
    return plots.animate_run(r, max_frames=5, dpi=30)


def test_animation_gif_inline_and_to_a_path(tmp_path):
    from IPython.core.formatters import DisplayFormatter

    anim = _animation()
    img = plots.animation_gif(anim, fps=5)
    assert img.data[:4] == b"GIF8"
    assert len(img.data) < 300_000
    with PIL.Image.open(io.BytesIO(img.data)) as gif:
        assert gif.format == "GIF" and gif.n_frames == 5
    bundle, _ = DisplayFormatter().format(img)
    assert "image/gif" in bundle

    out = tmp_path / "sub" / "run.gif"
    out.parent.mkdir()
    img2 = plots.animation_gif(anim, path=out, fps=5)
    assert out.read_bytes() == img2.data
    assert img2.data[:4] == b"GIF8"
    assert [p.name for p in out.parent.iterdir()] == ["run.gif"]  # no temporary file left
    plt.close("all")
