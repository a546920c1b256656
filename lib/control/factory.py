"""The controller factory: a spec string -> a controller for the simulator."""
from __future__ import annotations

from lib.control.drivers import HumanDriver
from lib.control.pd import PDController
from lib.control.policy import ModelPolicy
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
        return ModelPolicy.from_checkpoint(spec[len("model:"):].strip(), lens=lens)
    raise ConfigError(f"unknown controller {spec!r}; choose one of {', '.join(CONTROLLER_SPECS)}")
