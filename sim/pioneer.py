"""PioneerSim: a Pioneer 3-DX in a Map, in continuous simulated time, on PyBullet.

The body is a cylinder of the geometry's radius (the circle the estimator grows obstacles
by, so every pose the simulator reaches is one the configuration space calls free) and
floats just above the floor. Each physics step the drive sets its velocity from the ramped
command, PyBullet resolves the contacts with the walls, and the motion that results is what
the wheels, and so the odometry, report. Heading follows the wheels: a round body can always
turn in place. Driving into a wall stops it; at an angle it scrapes along the wall. A wheel
making less than half its commanded motion counts as stalled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from .bullet import p

from beliefbot.maps import PIONEER_3DX, Map, Pose, RobotGeometry, wrap_angle

from .errors import SimError
from .odometry import Odometer, OdometryModel
from .sonar import SonarModel, SonarRing
from .world import ROBOT, WORLD, Scene, build_world

_BODY_HEIGHT_M = 0.30
_BODY_Z_M = 0.02 + _BODY_HEIGHT_M / 2  # centre height: floats 2 cm above the floor
_STALL_MIN_SPEED_MPS = 0.02  # a wheel told to move slower than this cannot be said to stall
_STALL_FRACTION = 0.5  # a wheel making less than this share of its commanded motion is stalled


@dataclass(frozen=True)
class DriveModel:
    """The motor controller: limits, ramps and the body the physics moves.

    accel_mps2, rot_accel_radps2: the most the ramp changes each speed per second. Both ramp
      together, in proportion, so a turn keeps its radius while it starts and stops; and up
      and down alike, so a step longer than the ramp moves exactly speed x duration in all
      (what the ramp loses starting it gains stopping). Quicker than ARIA's defaults
      (0.3 m/s^2, 100 deg/s^2) so that short fixed-time steps are mostly cruise.
    max_forward_mps, max_rotate_radps: commands are clipped to these (ARIA's p3dx maxima).
    track_width_m: distance between the wheels, for wheel speeds.
    mass_kg: the body's mass. wall_friction: friction coefficient against walls. A robot
      pushing into a wall at an angle scrapes along it (about two thirds as fast as without
      friction, at the default); the wheels see only the forward part of that motion.
    physics_dt_s: the physics step; ``advance`` runs whole steps.
    """

    accel_mps2: float = 1.0
    rot_accel_radps2: float = 10.0
    max_forward_mps: float = 1.5
    max_rotate_radps: float = math.radians(300.0)
    track_width_m: float = 0.33
    mass_kg: float = 9.0
    wall_friction: float = 1.0
    physics_dt_s: float = 0.01

    def __post_init__(self) -> None:
        for name in ("accel_mps2", "rot_accel_radps2", "max_forward_mps", "max_rotate_radps",
                     "track_width_m", "mass_kg", "physics_dt_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise SimError(f"DriveModel.{name} = {value!r}: expected a positive number")
        if not (math.isfinite(self.wall_friction) and self.wall_friction >= 0):
            raise SimError(f"DriveModel.wall_friction = {self.wall_friction!r}: expected >= 0")

    def stopping_time_s(self, forward_mps: float, rotate_radps: float) -> float:
        """How long the ramp takes to bring these speeds to zero [s]."""
        return max(abs(forward_mps) / self.accel_mps2, abs(rotate_radps) / self.rot_accel_radps2)


class PioneerSim:
    """A simulated Pioneer in ``map``: set a velocity, advance time, read sensors.

    Its own PyBullet client (DIRECT unless ``gui``), so several can live in one process.
    ``sonar``: the SonarModel of the ring (None: ``SonarModel.realistic()``), fired over the
    map's walls and their surfaces for any number of sonars the ``geometry`` lists.
    All randomness comes from ``rng``: sonar noise, then odometry noise, in call order.
    Times are simulated seconds; ``advance`` runs whole physics steps, so the physics lags the
    clock by less than one step.
    """

    def __init__(self, map: Map, *, geometry: RobotGeometry = PIONEER_3DX,
                 start: Pose | None = None, sonar: SonarModel | None = None,
                 odometry: OdometryModel = OdometryModel(), drive: DriveModel = DriveModel(),
                 rng: np.random.Generator, gui: bool = False):
        if not isinstance(rng, np.random.Generator):
            raise SimError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self.map = map
        self.geometry = geometry
        self.sonar_model = SonarModel.realistic() if sonar is None else sonar
        self.odometry_model = odometry
        self.drive = drive
        self.rng = rng
        start = map.start if start is None else start
        self._check_pose(start, "start")
        self._odometer = Odometer(odometry, rng)
        cid = p.connect(p.GUI if gui else p.DIRECT)
        if cid < 0:
            raise SimError("cannot start a PyBullet GUI here (no display?); run without gui")
        self._client = cid
        try:
            self.scene, self.body = self._build_scene(start, gui)
            self._ring = SonarRing(geometry, self.sonar_model, map, self.scene, cid)
        except BaseException:   # a failed scene (or Ctrl-C while a big map builds) leaks no client
            self.close()
            raise
        self._x, self._y, self._theta = start.x, start.y, start.theta
        self._target = (0.0, 0.0)      # commanded forward, rotate
        self._ramped = (0.0, 0.0)      # what the motor controller drives right now
        self._measured = (0.0, 0.0)    # forward, rotate the body made in the last physics step
        self._stalled = (False, False)  # left, right wheel
        self._time_s = 0.0
        self._steps = 0
        self._stall_time_s = 0.0

    def _build_scene(self, start: Pose, gui: bool) -> tuple[Scene, int]:
        """The walls, floor and robot body in this client: (the static scene, robot body id)."""
        cid, map, geometry, drive = self._client, self.map, self.geometry, self.drive
        p.setGravity(0.0, 0.0, 0.0, physicsClientId=cid)
        p.setPhysicsEngineParameter(fixedTimeStep=drive.physics_dt_s, numSubSteps=0,
                                    physicsClientId=cid)
        scene = build_world(map, cid)
        for wall in scene.walls:
            p.changeDynamics(wall, -1, lateralFriction=drive.wall_friction, physicsClientId=cid)
        shape = p.createCollisionShape(p.GEOM_CYLINDER, radius=geometry.radius,
                                       height=_BODY_HEIGHT_M, physicsClientId=cid)
        visual = -1
        if gui:
            # the reference's footprint, 0.511 x 0.425 m, 0.21 m of it ahead of the axle
            visual = p.createVisualShape(p.GEOM_BOX,
                                         halfExtents=[0.2555, 0.2125, _BODY_HEIGHT_M / 2],
                                         visualFramePosition=[0.21 - 0.2555, 0.0, 0.0],
                                         rgbaColor=[0.8, 0.1, 0.1, 1.0], physicsClientId=cid)
            xmin, ymin, xmax, ymax = map.bounds
            centre = [(xmin + xmax) / 2, (ymin + ymax) / 2, 0.0]
            p.resetDebugVisualizerCamera(max(map.width, map.height), 0.0, -89.0, centre,
                                         physicsClientId=cid)
        robot = p.createMultiBody(drive.mass_kg, shape, visual, [start.x, start.y, _BODY_Z_M],
                                  _yaw_quaternion(start.theta), useMaximalCoordinates=True,
                                  physicsClientId=cid)
        # Bullet multiplies the two bodies' coefficients: the walls carry it, the robot has 1
        p.changeDynamics(robot, -1, linearDamping=0.0, angularDamping=0.0, lateralFriction=1.0,
                         physicsClientId=cid)
        p.setCollisionFilterGroupMask(robot, -1, ROBOT, WORLD, physicsClientId=cid)
        return scene, robot

    # -- commands and time -----------------------------------------------------------------

    @property
    def time_s(self) -> float:
        """Simulated seconds since creation."""
        return self._time_s

    @property
    def physics_dt_s(self) -> float:
        return self.drive.physics_dt_s

    def set_velocity(self, forward_mps: float, rotate_radps: float) -> None:
        """Command a body velocity, clipped to the drive's limits; held until changed."""
        forward_mps, rotate_radps = float(forward_mps), float(rotate_radps)
        if not (math.isfinite(forward_mps) and math.isfinite(rotate_radps)):
            raise SimError(f"velocity ({forward_mps}, {rotate_radps}) must be finite")
        d = self.drive
        self._target = (min(max(forward_mps, -d.max_forward_mps), d.max_forward_mps),
                        min(max(rotate_radps, -d.max_rotate_radps), d.max_rotate_radps))

    @property
    def stopping_time_s(self) -> float:
        """How long the drive takes to stop from its present speeds after set_velocity(0, 0) [s]."""
        return self.drive.stopping_time_s(*self._ramped)

    def advance(self, dt_s: float) -> None:
        """Integrate dt_s simulated seconds (>= 0) at the commanded velocity."""
        dt_s = float(dt_s)
        if not (math.isfinite(dt_s) and dt_s >= 0):
            raise SimError(f"advance({dt_s!r}): expected a duration >= 0 s")
        if self._client is None:
            raise SimError("this PioneerSim is closed")
        self._time_s += dt_s
        h = self.drive.physics_dt_s
        n = math.floor(self._time_s / h + 1e-9) - self._steps
        self._steps += n
        if self._ramped == (0.0, 0.0) and self._target == (0.0, 0.0):
            # standing still: nothing moves, so no physics to run (waiting costs no time)
            self._measured = (0.0, 0.0)
            self._stalled = (False, False)
            return
        for _ in range(n):
            self._physics_step(h)

    def _physics_step(self, h: float) -> None:
        d = self.drive
        v, w = self._ramped
        tv, tw = self._target
        # both speeds ramp along one straight line in (v, w), the slower one setting the pace,
        # so that the path keeps the commanded curvature while it speeds up and slows down
        steps_left = max(abs(tv - v) / (d.accel_mps2 * h), abs(tw - w) / (d.rot_accel_radps2 * h))
        if steps_left <= 1.0:
            v, w = tv, tw
        else:
            v, w = v + (tv - v) / steps_left, w + (tw - w) / steps_left
        self._ramped = (v, w)
        if v == 0.0 and w == 0.0:
            self._measured = (0.0, 0.0)
            self._stalled = (False, False)
            return
        cid, body = self._client, self.body
        x0, y0, theta0 = self._x, self._y, self._theta
        mid = theta0 + w * h / 2
        cos_mid, sin_mid = math.cos(mid), math.sin(mid)
        p.resetBaseVelocity(body, [v * cos_mid, v * sin_mid, 0.0], [0.0, 0.0, 0.0],
                            physicsClientId=cid)
        p.stepSimulation(physicsClientId=cid)
        (x1, y1, _), _ = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        theta1 = theta0 + w * h
        # the physics may only move the body in the plane; heading is the wheels' business
        p.resetBasePositionAndOrientation(body, [x1, y1, _BODY_Z_M], _yaw_quaternion(theta1),
                                          physicsClientId=cid)
        self._x, self._y, self._theta = x1, y1, wrap_angle(theta1)
        forward = (x1 - x0) * cos_mid + (y1 - y0) * sin_mid
        rotation = w * h
        self._measured = (forward / h, w)
        self._odometer.integrate(forward, rotation)
        half = d.track_width_m / 2
        self._stalled = (_wheel_stalled(v - w * half, forward / h - w * half),
                         _wheel_stalled(v + w * half, forward / h + w * half))
        if self._stalled[0] or self._stalled[1]:
            self._stall_time_s += h

    # -- state -----------------------------------------------------------------------------

    def true_pose(self) -> Pose:
        """Where the robot is, in the map frame."""
        return Pose(self._x, self._y, self._theta)

    def odometry(self) -> Pose:
        """The dead-reckoned pose in the odometry frame, with drift; (0, 0, 0) at the start."""
        return self._odometer.pose()

    def reset_odometry(self) -> None:
        """Odometry back to (0, 0, 0) where the robot stands (P2OS SETO)."""
        self._odometer.reset()

    def velocity(self) -> tuple[float, float]:
        """Measured forward [m/s] and rotate [rad/s] over the last physics step."""
        return self._measured

    def commanded_velocity(self) -> tuple[float, float]:
        """The ramped velocity the drive is applying now: forward [m/s], rotate [rad/s]."""
        return self._ramped

    def wheel_velocities(self) -> tuple[float, float]:
        """Measured left and right wheel speeds [m/s] over the last physics step."""
        v, w = self._measured
        half = self.drive.track_width_m / 2
        return v - w * half, v + w * half

    @property
    def stalled(self) -> bool:
        """True when a wheel was blocked in the last physics step."""
        return self._stalled[0] or self._stalled[1]

    @property
    def stalled_wheels(self) -> tuple[bool, bool]:
        """(left, right): which wheels were blocked in the last physics step (P2OS stall bits)."""
        return self._stalled

    @property
    def stall_time_s(self) -> float:
        """Total simulated time spent stalled [s]; compare two readings to ask 'stalled since?'."""
        return self._stall_time_s

    @property
    def moving(self) -> bool:
        """True while the drive applies a non-zero velocity."""
        return self._ramped != (0.0, 0.0)

    # -- sensors ---------------------------------------------------------------------------

    def fire_sonar(self, i: int) -> float:
        """Sonar ``i``'s reading now, from the pose now [m]: noisy, max_range if no echo."""
        if not (isinstance(i, (int, np.integer)) and 0 <= i < self.geometry.n_sonars):
            raise SimError(f"no sonar {i!r}; expected 0 to {self.geometry.n_sonars - 1}")
        return float(self._fire(np.array([i]))[0])

    def fire_sonars(self) -> np.ndarray:
        """Every sonar's reading now, all at once from the pose now: shape (n_sonars,), float64
        metres. A real ring takes n_sonars x fire_interval_s for that: see ``fire_ring``."""
        return self._fire(np.arange(self.geometry.n_sonars))

    def fire_ring(self) -> np.ndarray:
        """Fire the ring as a Pioneer does, one sonar at a time in ring order, advancing the clock
        by ``fire_interval_s`` before each: every reading is taken from the pose at its own
        firing. Shape (n_sonars,), float64 metres; takes n_sonars x fire_interval_s."""
        n, interval = self.geometry.n_sonars, self.sonar_model.fire_interval_s
        if self._ramped == (0.0, 0.0) and self._target == (0.0, 0.0):
            # standing still throughout: every firing sees the same pose, so cast them together
            self.advance(n * interval)
            return self._fire(np.arange(n))
        out = np.empty(n)
        for i in range(n):
            self.advance(interval)
            out[i] = self._fire(np.array([i]))[0]
        return out

    def _fire(self, which: np.ndarray) -> np.ndarray:
        if self._client is None:
            raise SimError("this PioneerSim is closed")
        return self._ring.fire(self._x, self._y, self._theta, which, self.rng)

    # -- the experimenter's hand -----------------------------------------------------------

    def kidnap(self, pose: Pose) -> None:
        """Teleport the robot to ``pose`` (map frame); odometry knows nothing of it."""
        client = self.client
        self._check_pose(pose, "kidnap pose")
        self._x, self._y, self._theta = pose.x, pose.y, pose.theta
        p.resetBasePositionAndOrientation(self.body, [pose.x, pose.y, _BODY_Z_M],
                                          _yaw_quaternion(pose.theta), physicsClientId=client)

    def _check_pose(self, pose: Pose, what: str) -> None:
        point = np.array([[pose.x, pose.y]])
        if not self.map.can_hold(point, self.geometry.radius)[0]:
            clearance = float(self.map.clearance(point)[0])
            where = (f"{clearance:.3f} m from a wall" if clearance > 0.0
                     else "inside an obstacle or outside the map")
            raise SimError(f"{what} {pose} in map '{self.map.name}' is {where}; the robot needs "
                           f"{self.geometry.radius} m of clearance")

    @property
    def client(self) -> int:
        """The PyBullet physics client id of this simulation (for extra ray tests or debugging)."""
        if self._client is None:
            raise SimError("this PioneerSim is closed")
        return self._client

    @property
    def closed(self) -> bool:
        return self._client is None

    def close(self) -> None:
        """Disconnect the physics client. Safe to call more than once."""
        if self._client is not None:
            p.disconnect(physicsClientId=self._client)
            self._client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _yaw_quaternion(theta: float) -> list[float]:
    return [0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2)]


def _wheel_stalled(commanded_mps: float, actual_mps: float) -> bool:
    if abs(commanded_mps) < _STALL_MIN_SPEED_MPS:
        return False
    return actual_mps * commanded_mps < _STALL_FRACTION * commanded_mps * commanded_mps
