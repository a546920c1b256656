"""Controllers: the authors' lane detector and PD, a human-like driver, and the factory."""
from __future__ import annotations

from lib.control.drivers import HumanDriver
from lib.control.lane import LineDetection, detect_line, draw_overlay, real_to_frame
from lib.control.pd import PDController, pd_step
from lib.errors import ConfigError

CONTROLLER_SPECS = ("manual", "pd", "pd-literal", "model:PATH.pt")
"""The specs :func:`make_controller` accepts."""


def make_controller(spec: str, track=None, seed: int = 0, speed: float = 0.6, lens: str = "left"):
    """A controller for ``run_closed_loop``: "manual" | "pd" | "pd-literal" | "model:PATH.pt".

    track and speed are used by "manual" (a Track, name or path; nominal m/s); lens by the PD
    and the model.
    """
    spec = str(spec).strip()
    if spec == "manual":
        return HumanDriver(track, seed=seed, speed=speed)
    if spec in ("pd", "pd-literal"):
        return PDController(literal_ts=spec == "pd-literal", lens=lens)
    if spec.startswith("model:") and spec[len("model:"):].strip():
        from lib.evaluate import ModelPolicy   # lazily: lib.evaluate imports torch and the models
        return ModelPolicy.from_checkpoint(spec[len("model:"):].strip(), lens=lens)
    raise ConfigError(f"unknown controller {spec!r}; choose one of {', '.join(CONTROLLER_SPECS)}")


__all__ = ["CONTROLLER_SPECS", "HumanDriver", "LineDetection", "PDController", "detect_line",
           "draw_overlay", "make_controller", "pd_step", "real_to_frame"]
