"""The pymunk car: kinematic turn radius, slip at the limit, servo, speed hold, collisions."""
from __future__ import annotations

import math

import numpy as np
import pytest

from lib import config
from lib.sim import car as carmod
from lib.sim.car import Car, turn_radius


def drive_circle(speed: float, steer: float, seconds: float = 8.0):
    """Hold ``steer`` at ``speed``; fit a circle to the rear axle's last half -> (R m, car, max |slip|)."""
    car = Car(0.0, 0.0, 0.0, speed)
    car.command(steer)
    n = int(seconds * carmod.PHYSICS_HZ)
    pts, slip = [], 0.0
    for i in range(n):
        car.step()
        if i >= n // 2:
            pts.append(car.pose()[:2])
            slip = max(slip, abs(car.slip_front), abs(car.slip_rear))
    p = np.asarray(pts)
    a = np.c_[2 * p, np.ones(len(p))]
    cx, cy, k = np.linalg.lstsq(a, (p ** 2).sum(1), rcond=None)[0]
    return math.sqrt(k + cx * cx + cy * cy), car, slip


@pytest.mark.parametrize("steer", [0.15, config.STEER_LIMIT])
def test_low_speed_radius_is_kinematic(steer):
    radius, car, _ = drive_circle(0.3, steer)
    assert radius == pytest.approx(turn_radius(steer), rel=0.02)
    assert car.steer == pytest.approx(steer)


def test_slip_at_high_lateral_acceleration():
    radius, car, slip = drive_circle(3.0, config.STEER_LIMIT)
    assert radius > 1.25 * turn_radius(config.STEER_LIMIT)       # runs wide
    sat_front = carmod.MU_FRONT * carmod.N_FRONT / carmod.C_FRONT  # slip where the front saturates
    assert slip > sat_front
    assert car.velocity_body()[0] > 2.0                            # slides wide, does not spin


def test_grips_at_test_speed_on_the_tightest_turn():
    radius_needed = 1.2                                        # a_lat = 1.2 m/s^2 at 1.2 m/s
    steer = math.atan(config.WHEELBASE / radius_needed)
    radius, car, slip = drive_circle(config.SPEED_HIGH, steer)
    assert slip < 0.5 * carmod.MU_FRONT * carmod.N_FRONT / carmod.C_FRONT
    assert radius == pytest.approx(radius_needed, rel=0.05)
    assert turn_radius(config.STEER_LIMIT) < 1.0              # full lock is tighter than any track


def test_servo_rate_limit_lag_and_clip():
    car = Car(0.0, 0.0, 0.0, 0.6)
    car.command(1.0)                                           # clipped to the steering limit
    assert car.steer_target == config.STEER_LIMIT
    angles = []
    for _ in range(60):
        car.step()
        angles.append(car.steer)
    rate = np.diff(np.r_[0.0, angles]) * carmod.PHYSICS_HZ
    assert rate.max() <= carmod.SERVO_RATE + 1e-9
    assert rate[0] == pytest.approx(carmod.SERVO_RATE)        # a big step starts rate-limited
    assert angles[-1] == pytest.approx(config.STEER_LIMIT, abs=0.01)  # settled after 0.3 s
    car.command(config.STEER_LIMIT - 0.01)                     # a small step is a first-order lag
    car.step()
    assert car.steer - (config.STEER_LIMIT - 0.01) == pytest.approx(
        (angles[-1] - (config.STEER_LIMIT - 0.01)) * (1 - car.dt / carmod.SERVO_TAU))


def test_speed_is_held():
    car = Car(0.0, 0.0, 0.0, 0.0, set_speed=config.SPEED_HIGH)
    for _ in range(400):
        car.step()
    u, v, r = car.velocity_body()
    assert u == pytest.approx(config.SPEED_HIGH, rel=1e-3)
    assert abs(v) < 1e-9 and abs(r) < 1e-9


def test_collision_is_counted():
    car = Car(0.0, 0.0, 0.0, 1.0)
    car.add_obstacle(1.5, 0.0, 0.1)
    car.add_wall((5.0, -1.0), (5.0, 1.0))
    for _ in range(200):
        car.step()
    assert car.collisions == 1
    car.place(3.0, 0.0, 0.0, 1.0)
    for _ in range(400):
        car.step()
    assert car.collisions == 2
