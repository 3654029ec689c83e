"""The pymunk field: walls, one goal (posts, box, goal-line sensor), a ball, two car-like robots.

Top-down 2D, SI units, origin at the field centre, x toward the goal (on the +x end wall),
y to the left. Robots are dynamic boxes dragged by a kinematic "control body" through a
pivot joint and a gear joint with force limits (pymunk's top-down friction recipe), so they
push the ball and each other with a bounded force and never slide sideways unless shoved.
The 4-wheel steering is the symmetric bicycle model: both axles steer by ±delta, so the
yaw rate is 2 v tan(delta) / wheelbase. Contacts are recorded by collision callbacks that
only set flags (no Python runs per contact beyond that).
"""

from __future__ import annotations

import functools
import math

import pymunk

# Chipmunk's own functions (what pymunk's Body properties call, on ``body._body``): the
# substep loop calls them ~40 times a step, and pymunk's Python wrappers cost more than them
from pymunk._chipmunk import lib as _CP

from vslearn.world.profiles import ROLES, WorldProfile

BALL, SHOOTER, PASSER, WALL, GOAL_SENSOR, END_WALL = 1, 2, 3, 4, 5, 6
ROLE_TYPE = {"shooter": SHOOTER, "passer": PASSER}


class Robot:
    """One car-like robot: its body, control body and drive state (speed and steering lag)."""

    def __init__(self, space: pymunk.Space, role: str, params, max_force: float):
        self.role = role
        self.params = params
        self.body = pymunk.Body(
            params.mass, pymunk.moment_for_box(params.mass, (params.length, params.width))
        )
        self.shape = pymunk.Poly.create_box(self.body, (params.length, params.width), radius=0.0)
        self.shape.collision_type = ROLE_TYPE[role]
        self.shape.elasticity = params.elasticity
        self.shape.friction = params.friction
        self.control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        pivot = pymunk.PivotJoint(self.control, self.body, (0, 0), (0, 0))
        pivot.max_bias = 0.0
        pivot.max_force = max_force
        gear = pymunk.GearJoint(self.control, self.body, 0.0, 1.0)
        gear.max_bias = 0.0
        gear.max_force = max_force * params.length  # torque limit of the same order
        space.add(self.body, self.shape, self.control, pivot, gear)
        self.speed = 0.0  # actual drive speed, m/s (after lag and gain)
        self.steer = 0.0  # actual steering angle, rad
        self.v_cmd = 0
        self.phi_cmd = 0
        self._max_steer = math.radians(params.max_steer_deg)
        self._half_wb = params.wheelbase / 2

    def place(self, x: float, y: float, theta: float) -> None:
        self.body.position = (x, y)
        self.body.angle = theta
        self.body.velocity = (0.0, 0.0)
        self.body.angular_velocity = 0.0
        self.control.position = (x, y)
        self.control.angle = theta
        self.control.velocity = (0.0, 0.0)
        self.control.angular_velocity = 0.0
        self.speed = 0.0
        self.steer = 0.0
        self.v_cmd = self.phi_cmd = 0


class Field:
    """The pymunk space with every body of the world and the contact flags of the last step."""

    def __init__(self, profile: WorldProfile):
        f, b = profile.field, profile.ball
        self.profile = profile
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.damping = 1.0
        hl, hw, gw = f.length / 2, f.width / 2, f.goal_width / 2
        self.half_length, self.half_width = hl, hw
        static = self.space.static_body
        post_y = gw + f.post_radius
        wall_r = 0.01
        segments = [
            ((-hl, -hw), (hl, -hw), WALL),
            ((-hl, hw), (hl, hw), WALL),
            ((-hl, -hw), (-hl, hw), WALL),
            ((hl, -hw), (hl, -post_y), END_WALL),
            ((hl, post_y), (hl, hw), END_WALL),
            # the goal box behind the line
            ((hl, -post_y), (hl + f.goal_depth, -post_y), WALL),
            ((hl, post_y), (hl + f.goal_depth, post_y), WALL),
            ((hl + f.goal_depth, -post_y), (hl + f.goal_depth, post_y), WALL),
        ]
        shapes = []
        for a, c, kind in segments:
            s = pymunk.Segment(static, a, c, wall_r)
            s.collision_type = kind
            s.elasticity = f.wall_elasticity
            s.friction = 0.3
            shapes.append(s)
        for sign in (-1, 1):
            post = pymunk.Circle(static, f.post_radius, (hl, sign * post_y))
            post.collision_type = WALL
            post.elasticity = f.wall_elasticity
            shapes.append(post)
        # goal-line sensor: the ball overlaps it only once it has wholly crossed the line
        x0 = hl + 2 * b.radius
        sensor = pymunk.Poly(
            static, [(x0, -gw), (hl + f.goal_depth, -gw), (hl + f.goal_depth, gw), (x0, gw)]
        )
        sensor.sensor = True
        sensor.collision_type = GOAL_SENSOR
        shapes.append(sensor)
        self.space.add(*shapes)

        self.ball = pymunk.Body(b.mass, pymunk.moment_for_circle(b.mass, 0, b.radius))
        self.ball_shape = pymunk.Circle(self.ball, b.radius)
        self.ball_shape.collision_type = BALL
        self.ball_shape.elasticity = b.elasticity
        self.ball_shape.friction = b.friction
        self.space.add(self.ball, self.ball_shape)
        max_force = {r: profile.robots[r].max_force for r in ROLES}
        self.robots = {r: Robot(self.space, r, profile.robots[r], max_force[r]) for r in ROLES}
        self._decel = b.rolling_friction
        self.reset_flags()
        self.space.on_collision(BALL, GOAL_SENSOR, begin=self._on_goal)
        self.space.on_collision(BALL, END_WALL, begin=self._on_end_wall)
        self.space.on_collision(BALL, SHOOTER, begin=self._on_touch, data="shooter")
        self.space.on_collision(BALL, PASSER, begin=self._on_touch, data="passer")
        self.space.on_collision(SHOOTER, PASSER, begin=self._on_robots)
        self.last_touch: str | None = None
        self.touched: set[str] = set()  # the robots that touched the ball since it was placed
        self.on_pass_touch = None  # called when the shooter touches a ball the passer touched last

    # -- contact flags -------------------------------------------------------------------
    def reset_flags(self) -> None:
        self.goal_hit = False
        self.end_wall_hit = False
        self.robot_contacts = 0

    def _on_goal(self, arbiter, space, data) -> None:
        self.goal_hit = True

    def _on_end_wall(self, arbiter, space, data) -> None:
        self.end_wall_hit = True

    def _on_touch(self, arbiter, space, role) -> None:
        if role == "shooter" and self.last_touch == "passer" and self.on_pass_touch is not None:
            self.on_pass_touch()
        self.last_touch = role
        self.touched.add(role)

    def _on_robots(self, arbiter, space, data) -> None:
        self.robot_contacts += 1

    # -- stepping ------------------------------------------------------------------------
    def place_ball(self, x: float, y: float, vx: float = 0.0, vy: float = 0.0) -> None:
        self.ball.position = (x, y)
        self.ball.velocity = (vx, vy)
        self.ball.angular_velocity = 0.0
        self.last_touch = None
        self.touched = set()

    def advance(self, dt: float, substeps: int) -> None:
        """Advance dt seconds in ``substeps`` pymunk steps, with the drives and rolling friction."""
        h = dt / substeps
        # each robot's drive: a first-order lag of speed and steering toward the command (its
        # targets fixed for the step), then its control body's velocity, every substep
        drives = []
        for robot in self.robots.values():
            p = robot.params
            drives.append(
                (
                    robot,
                    robot.body._body,
                    robot.control._body,
                    _alpha(h, p.motor_lag),
                    _alpha(h, p.steer_lag),
                    p.motor_gain * p.max_speed * robot.v_cmd,
                    robot._max_steer * robot.phi_cmd,
                    robot._half_wb,
                )
            )
        ball = self.ball._body
        dv = self._decel * h
        step = _space_step(self.space)
        cos, sin, tan, hypot = math.cos, math.sin, math.tan, math.hypot
        get_angle, get_velocity = _CP.cpBodyGetAngle, _CP.cpBodyGetVelocity
        set_velocity, set_angular = _CP.cpBodySetVelocity, _CP.cpBodySetAngularVelocity
        get_angular = _CP.cpBodyGetAngularVelocity
        for _ in range(substeps):
            for robot, body, control, a_speed, a_steer, v_to, steer_to, half_wb in drives:
                speed = robot.speed + (v_to - robot.speed) * a_speed
                steer = robot.steer + (steer_to - robot.steer) * a_steer
                robot.speed, robot.steer = speed, steer
                theta = get_angle(body)
                set_velocity(control, (speed * cos(theta), speed * sin(theta)))
                set_angular(control, speed * tan(steer) / half_wb)
            v = get_velocity(ball)
            vx, vy = v.x, v.y
            speed = hypot(vx, vy)
            if speed > 0.0:
                k = max(0.0, 1.0 - dv / speed)
                set_velocity(ball, (vx * k, vy * k))
                set_angular(ball, get_angular(ball) * 0.9)
            step(h)

    def ball_distance_to(self, role: str) -> float:
        """Distance from the ball's surface to the robot's body (negative when overlapping)."""
        return (
            self.robots[role].shape.point_query(self.ball.position).distance
            - self.ball_shape.radius
        )


def _space_step(space: pymunk.Space):
    """``space.step``, or Chipmunk's step itself when pymunk's wrapper has nothing to do
    around it: no body added since the last step (pymunk checks their masses once), nothing
    added or removed, no post-step callback (the world's collision callbacks only set flags).
    The wrapper's bookkeeping costs more than a substep of this small space."""
    try:  # pymunk 7's private state; another version's wrapper is simply called
        busy = (
            space.threaded
            or space._bodies_to_check
            or space._post_step_callbacks
            or space._add_later
            or space._remove_later
        )
        handle = space._space
    except AttributeError:
        return space.step
    if busy:
        return space.step
    return functools.partial(_CP.cpSpaceStep, handle)  # a C call: no Python frame


def _alpha(h: float, tau: float) -> float:
    """Fraction of the way a first-order lag of time constant tau moves in h seconds."""
    return 1.0 if tau <= 0 else 1.0 - math.exp(-h / tau)
