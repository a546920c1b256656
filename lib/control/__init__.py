"""Controllers: the authors' lane detector and PD, pure pursuit, a person-like driver, a trained
model as a policy (:mod:`lib.control.policy`, imported on demand: it needs torch), the factory."""
from __future__ import annotations

from lib.control.drivers import HumanDriver
from lib.control.factory import CONTROLLER_SPECS, make_controller
from lib.control.lane import LineDetection, detect_line, draw_overlay, real_to_frame
from lib.control.pd import PDController, pd_step
from lib.control.pursuit import pure_pursuit, pursuit_angle

__all__ = ["CONTROLLER_SPECS", "HumanDriver", "LineDetection", "PDController", "detect_line",
           "draw_overlay", "make_controller", "pd_step", "pure_pursuit", "pursuit_angle",
           "real_to_frame"]
