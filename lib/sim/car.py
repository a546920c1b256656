"""The MIT Racecar as a pymunk rigid body: a dynamic bicycle model with saturating tyres.

Dynamics model (planar, body frame x forward, y left, yaw rate r, all SI):

* Body: a 0.55 m x 0.30 m box of 3.5 kg (``LENGTH``, ``WIDTH``, ``MASS``), moment of inertia of
  a uniform box, I = m (l^2 + w^2) / 12 = 0.115 kg m^2. The centre of mass sits midway between
  the axles (a = b = WHEELBASE / 2 = 0.1625 m), so each axle carries N = m g / 2 = 17.2 N.
* Steering servo: the command is clipped to +-STEER_LIMIT (0.34 rad), then followed by a
  first-order lag (time constant ``SERVO_TAU`` = 0.05 s) whose rate is limited to
  ``SERVO_RATE`` = 5 rad/s.
* Tyres (bicycle model): slip angles alpha_f = delta - atan2(v + a r, u),
  alpha_r = -atan2(v - b r, u), with u floored at ``V_SLIP_MIN`` = 0.25 m/s in the denominator;
  lateral forces F = C alpha with cornering stiffness ``C_FRONT`` = 60 N/rad, ``C_REAR`` =
  80 N/rad (a slight understeer, 0.007 rad per m/s^2), saturated at mu N (friction circle:
  the limit shrinks with the axle's drive force) with ``MU_FRONT`` = 0.65 and ``MU_REAR`` =
  0.75 (rubber on glossy tiles, mu ~ 0.7; the front's lower effective grip stands for the
  lateral load transfer of a stiffer front end and makes the car understeer at the limit
  instead of spinning). The car grips up to a_lat ~ 0.65 g = 6.4 m/s^2 and slides beyond (at
  1.2 m/s on a 0.9 m radius a_lat = 1.6 m/s^2, well inside). Each axle's force acts at the
  axle, the front one in the steered wheel's frame.
* Speed: a P controller on the longitudinal speed u, F_x = m K_V (v_set - u), K_V = 10 /s,
  clipped to +-``F_DRIVE_MAX`` = 0.3 m g, split equally between the axles (the chassis is
  4WD). No rolling resistance or drag: the only losses are the tyres' own.
* Integration: pymunk (Chipmunk, semi-implicit Euler) at ``PHYSICS_HZ`` = 200 Hz, i.e.
  ``SUBSTEPS`` = 8 physics steps per 25 Hz control step. No gravity in the plane.
* Collisions: the body's box has collision type ``CAR``; static walls and obstacles added with
  :meth:`Car.add_obstacle` / :meth:`Car.add_wall` have type ``OBSTACLE``; every new contact
  (pymunk 7 ``space.on_collision`` begin callback) increments :attr:`Car.collisions`.

The reported pose (``x``, ``y``, ``yaw``) is the rear-axle pose, the point the camera and the
pure-pursuit geometry use; :meth:`Car.centre` gives the body's centre (the centre of mass).
"""
from __future__ import annotations

import math

import pymunk

from lib import config

LENGTH = 0.55
"""Body length, bumper to bumper, m."""
WIDTH = 0.30
"""Body width, m."""
MASS = 3.5
"""Mass, kg."""
G = 9.81
"""Gravity, m/s^2."""
MU_FRONT = 0.65
"""Effective tyre-floor friction coefficient of the front axle."""
MU_REAR = 0.75
"""Effective tyre-floor friction coefficient of the rear axle."""
C_FRONT = 60.0
"""Front axle cornering stiffness, N/rad."""
C_REAR = 80.0
"""Rear axle cornering stiffness, N/rad."""
SERVO_TAU = 0.05
"""Steering servo first-order time constant, s."""
SERVO_RATE = 5.0
"""Steering servo rate limit, rad/s."""
K_V = 10.0
"""Speed controller gain, 1/s (force = m K_V (v_set - u))."""
F_DRIVE_MAX = 0.3 * MASS * G
"""Drive / brake force limit, N."""
V_SLIP_MIN = 0.25
"""Floor of the longitudinal speed in the slip-angle denominators, m/s (keeps 200 Hz stable)."""
PHYSICS_HZ = 200.0
"""Physics rate, Hz."""
SUBSTEPS = int(round(PHYSICS_HZ / config.CONTROL_HZ))
"""Physics steps per control step (8)."""
CAR, OBSTACLE = 1, 2
"""pymunk collision types of the car and of walls / obstacles."""

A_FRONT = config.WHEELBASE / 2
"""Centre of mass to front axle, m."""
B_REAR = config.WHEELBASE / 2
"""Centre of mass to rear axle, m."""
N_FRONT = MASS * G * B_REAR / config.WHEELBASE
"""Normal load on the front axle, N."""
N_REAR = MASS * G * A_FRONT / config.WHEELBASE
"""Normal load on the rear axle, N."""
_GRIP_F2 = (MU_FRONT * N_FRONT) ** 2
_GRIP_R2 = (MU_REAR * N_REAR) ** 2


def turn_radius(steer: float, wheelbase: float = config.WHEELBASE) -> float:
    """Kinematic radius of the rear axle's circle, L / tan(delta), m (inf when straight)."""
    t = math.tan(abs(steer))
    return math.inf if t == 0 else wheelbase / t


class Car:
    """One car in its own pymunk space; :meth:`step` advances one physics step of 1/200 s."""

    def __init__(self, x: float, y: float, yaw: float, speed: float, set_speed: float | None = None):
        """A car whose rear axle is at (x, y) m heading ``yaw`` rad, moving at ``speed`` m/s."""
        self.space = pymunk.Space()
        self.body = pymunk.Body(MASS, pymunk.moment_for_box(MASS, (LENGTH, WIDTH)))
        self.shape = pymunk.Poly.create_box(self.body, (LENGTH, WIDTH))
        self.shape.collision_type = CAR
        self.space.add(self.body, self.shape)
        self.collisions = 0
        self.space.on_collision(CAR, OBSTACLE, begin=self._on_contact)
        self.dt = 1.0 / PHYSICS_HZ
        self.set_speed = speed if set_speed is None else set_speed
        self.steer = 0.0          # actual wheel angle, rad
        self.steer_target = 0.0   # servo set point (the command in effect), rad
        self.slip_front = self.slip_rear = 0.0
        self.place(x, y, yaw, speed)

    def _on_contact(self, arbiter, space, data) -> None:
        self.collisions += 1

    def add_obstacle(self, x: float, y: float, radius: float) -> None:
        """Add a static round obstacle of ``radius`` m at (x, y)."""
        shape = pymunk.Circle(self.space.static_body, radius, (x, y))
        shape.collision_type = OBSTACLE
        self.space.add(shape)

    def add_wall(self, a: tuple, b: tuple, radius: float = 0.02) -> None:
        """Add a static wall segment from ``a`` to ``b`` (m), ``radius`` m thick on each side."""
        shape = pymunk.Segment(self.space.static_body, a, b, radius)
        shape.collision_type = OBSTACLE
        self.space.add(shape)

    def place(self, x: float, y: float, yaw: float, speed: float) -> None:
        """Teleport: rear axle at (x, y), heading ``yaw``, straight ahead at ``speed`` m/s."""
        c, s = math.cos(yaw), math.sin(yaw)
        self.body.position = (x + B_REAR * c, y + B_REAR * s)
        self.body.angle = yaw
        self.body.velocity = (speed * c, speed * s)
        self.body.angular_velocity = 0.0
        self.steer = self.steer_target = 0.0
        self.space.reindex_shapes_for_body(self.body)

    def command(self, steer: float) -> None:
        """Set the servo's target (rad, + = left), clipped to +-STEER_LIMIT."""
        self.steer_target = max(-config.STEER_LIMIT, min(config.STEER_LIMIT, float(steer)))

    def step(self) -> None:
        """Advance the servo, the tyre and drive forces and the rigid body by one physics step."""
        dt = self.dt
        body = self.body
        # servo: first-order lag with a rate limit
        rate = (self.steer_target - self.steer) / SERVO_TAU
        rate = max(-SERVO_RATE, min(SERVO_RATE, rate))
        self.steer = delta = self.steer + rate * dt
        # body-frame velocities
        th = body.angle
        c, s = math.cos(th), math.sin(th)
        vx, vy = body.velocity
        u = c * vx + s * vy
        v = -s * vx + c * vy
        r = body.angular_velocity
        ue = max(abs(u), V_SLIP_MIN)
        self.slip_front = af = delta - math.atan2(v + A_FRONT * r, ue)
        self.slip_rear = ar = -math.atan2(v - B_REAR * r, ue)
        fx = 0.5 * max(-F_DRIVE_MAX, min(F_DRIVE_MAX, MASS * K_V * (self.set_speed - u)))
        lim_f = math.sqrt(max(_GRIP_F2 - fx * fx, 0.0))
        lim_r = math.sqrt(max(_GRIP_R2 - fx * fx, 0.0))
        fyf = max(-lim_f, min(lim_f, C_FRONT * af))
        fyr = max(-lim_r, min(lim_r, C_REAR * ar))
        cd, sd = math.cos(delta), math.sin(delta)
        ffy = fx * sd + fyf * cd           # front axle force, body y
        flx = fx * cd - fyf * sd + fx      # front + rear, body x
        fly = ffy + fyr
        body.force = (c * flx - s * fly, s * flx + c * fly)
        body.torque = A_FRONT * ffy - B_REAR * fyr
        self.space.step(dt)

    # ---- read-outs ---------------------------------------------------------------------------
    def pose(self) -> tuple[float, float, float]:
        """Rear-axle pose (x m, y m, yaw rad)."""
        th = self.body.angle
        px, py = self.body.position
        return px - B_REAR * math.cos(th), py - B_REAR * math.sin(th), th

    def centre(self) -> tuple[float, float]:
        """Centre of the body (the centre of mass), m."""
        px, py = self.body.position
        return px, py

    def velocity_body(self) -> tuple[float, float, float]:
        """(u forward m/s, v lateral m/s at the centre of mass, r yaw rate rad/s)."""
        th = self.body.angle
        c, s = math.cos(th), math.sin(th)
        vx, vy = self.body.velocity
        return c * vx + s * vy, -s * vx + c * vy, self.body.angular_velocity
