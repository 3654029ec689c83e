"""SoccerWorld: the pymunk field, two robot cameras, rewards and events, at 10 Hz.

One ``step`` applies both robots' actions for dt = 0.1 s (``episode.substeps`` pymunk
steps), then reads the contacts and the geometry: events, rewards, done, and what each
camera sees. Rewards as in the paper: the passer +1 when the ball reaches the shooter
(after the passer touched it last), the shooter +1 on a goal, both -0.3 when the robots
collide. See docs/world.md for every number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pymunk._chipmunk import lib as _CP

from vslearn.actions import ACTIONS, N_ACTIONS
from vslearn.world.camera import Camera, view_features
from vslearn.world.physics import Field
from vslearn.world.profiles import ROLES, WorldProfile, load_world_profile
from vslearn.world.render import COLOURS, CameraRenderer, top_view
from vslearn.world.scenarios import SCENARIOS, start_configuration

DT = 0.1
EVENTS = ("pass", "goal", "collision", "timeout", "out")
PASS_REWARD, GOAL_REWARD, COLLISION_REWARD = 1.0, 1.0, -0.3
_OTHER = {"shooter": "passer", "passer": "shooter"}
#: (v, phi) per action index as Python ints (ACTIONS' rows, without indexing numpy each step)
_COMMANDS = tuple((int(v), int(phi)) for v, phi in ACTIONS)
# pymunk's body properties read as Chipmunk's functions on ``body._body`` (what the
# properties call): the world reads them every step, and the Python wrappers cost more
_POSITION, _VELOCITY = _CP.cpBodyGetPosition, _CP.cpBodyGetVelocity
_ANGLE, _ANGULAR_VELOCITY = _CP.cpBodyGetAngle, _CP.cpBodyGetAngularVelocity


@dataclass
class Observation:
    """What one robot gets after a step. ``truth`` is the world state, for scripted
    baselines and debugging only: a learner must use ``features`` (or ``image``)."""

    role: str
    features: dict
    image: np.ndarray | None = None
    truth: dict = field(default_factory=dict, repr=False)
    dropped: bool = False


@dataclass
class StepResult:
    observations: dict[str, Observation]
    rewards: dict[str, float]
    events: list[str]
    done: bool
    truth: dict


def _seed_sequence(seed) -> np.random.SeedSequence:
    """A fresh SeedSequence for ``seed``. A caller's SeedSequence is copied, not used: spawning
    from one is stateful, so the same object given twice would otherwise start two different
    episodes."""
    if isinstance(seed, np.random.SeedSequence):
        return np.random.SeedSequence(
            seed.entropy, spawn_key=seed.spawn_key, pool_size=seed.pool_size
        )
    return np.random.SeedSequence(seed)


class SoccerWorld:
    """The world of the paper's section 6 (see the module docstring and docs/world.md)."""

    def __init__(
        self,
        profile: str | WorldProfile = "sim",
        seed=None,
        images: bool = False,
        max_steps: int | None = None,
    ):
        self.profile = profile if isinstance(profile, WorldProfile) else load_world_profile(profile)
        self.images = bool(images)
        self.dt = DT
        self._max_steps_override = max_steps
        self._seed(seed)
        self.field = Field(self.profile)
        self.cameras = {r: Camera(self.profile.cameras[r]) for r in ROLES}
        self.renderers = (
            {r: CameraRenderer(self.cameras[r], self.profile, self._render_rng) for r in ROLES}
            if self.images
            else {}
        )
        f = self.profile.field
        hl, gw, gh = f.length / 2, f.goal_width / 2, f.goal_height
        # the goal mouth, in the order top-left, top-right, bottom-right, bottom-left seen from the field
        self._goal_world = np.array([[hl, gw, gh], [hl, -gw, gh], [hl, -gw, 0.0], [hl, gw, 0.0]])
        self._box_local = {}
        for role in ROLES:
            p = self.profile.robots[role]
            self._box_local[role] = np.array(
                [
                    [
                        (1 if i & 1 else -1) * p.length / 2,
                        (1 if i & 2 else -1) * p.width / 2,
                        p.height if i & 4 else 0.0,
                    ]
                    for i in range(8)
                ]
            )
        self._box_stack = np.stack([self._box_local[r] for r in ROLES])
        self._box_xy = [self._box_local[r][:, :2].tolist() for r in ROLES]
        self._points = np.zeros((len(ROLES), 13, 3))
        self._points[:, 0, 2] = self.profile.ball.radius
        self._points[:, 1:5] = self._goal_world
        self._points[::-1, 5:, 2] = self._box_stack[:, :, 2]
        self._focal = np.array([self.cameras[r].focal for r in ROLES])[:, None, :]
        self._centre = np.array([self.cameras[r].centre for r in ROLES])[:, None, :]
        self._goal_truth = {"x": hl, "y": 0.0, "width": f.goal_width, "height": gh}
        self.scenario = "pass"
        self.max_steps = self._max_steps("pass")
        self.step_count = 0
        self.done = True
        self.passed = self.scored = False
        self.collisions = 0
        self.truth: dict = {}
        self._pass_touch = False

    # -- seeding and reset -----------------------------------------------------------------
    def _seed(self, seed) -> None:
        ss = _seed_sequence(seed)
        episode_ss, render_ss = ss.spawn(2)
        self.rng = np.random.default_rng(episode_ss)
        self._render_rng = np.random.default_rng(render_ss)

    def _max_steps(self, scenario: str) -> int:
        return int(self._max_steps_override or self.profile.max_steps(scenario))

    @property
    def t(self) -> float:
        return self.step_count * self.dt

    def reset(
        self, scenario: str = "pass", seed=None, max_steps: int | None = None
    ) -> dict[str, Observation]:
        """Start an episode of ``scenario`` (poses drawn from the world's generator)."""
        if scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {scenario!r} (choose from {', '.join(SCENARIOS)})")
        if seed is not None:
            self._seed(seed)
        if max_steps is not None:
            self._max_steps_override = max_steps
        self.scenario = scenario
        self.max_steps = self._max_steps(scenario)
        cfg = start_configuration(self.profile, scenario, self.rng)
        for role in ROLES:
            self.field.robots[role].place(*cfg[role])
        self.field.place_ball(*cfg["ball"])
        self.field.reset_flags()
        self.field.space.reindex_shapes_for_body(self.field.ball)
        for robot in self.field.robots.values():
            self.field.space.reindex_shapes_for_body(robot.body)
        self.step_count = 0
        self.done = False
        self.passed = self.scored = False
        self.collisions = 0
        self._pass_touch = False
        self.field.on_pass_touch = self._on_pass_touch
        observations, self.truth = self._observe()
        return observations

    def _on_pass_touch(self) -> None:
        self._pass_touch = True

    # -- stepping ------------------------------------------------------------------------
    def step(self, actions: dict[str, int], observe=None) -> StepResult:
        """Apply {"passer": a, "shooter": a} (action indices; a missing role stops) for dt.

        ``observe``: the roles whose camera features are wanted (default: both); the others
        have no entry in ``observations`` (their random draws of the frame noise are made
        all the same, so the world's stream does not depend on it). With images, both."""
        if self.done:
            raise RuntimeError("the episode is over: call reset()")
        for role in ROLES:
            a = int(actions.get(role, 0))
            if not 0 <= a < N_ACTIONS:
                raise ValueError(f"action {a} of the {role} is not in 0..{N_ACTIONS - 1}")
            robot = self.field.robots[role]
            robot.v_cmd, robot.phi_cmd = _COMMANDS[a]
        fld = self.field
        fld.reset_flags()
        fld.advance(self.dt, self.profile.episode.substeps)
        self.step_count += 1
        events: list[str] = []
        rewards = {"shooter": 0.0, "passer": 0.0}
        done = False
        if not self.passed and (
            self._pass_touch
            or (
                fld.last_touch == "passer"
                and fld.ball_distance_to("shooter") < self.profile.episode.pass_reach
            )
        ):
            self.passed = True
            events.append("pass")
            rewards["passer"] += PASS_REWARD
            done = done or self.scenario == "pass"
        if fld.goal_hit and not self.scored:
            self.scored = True
            events.append("goal")
            rewards["shooter"] += GOAL_REWARD
            done = True
        if fld.robot_contacts:
            self.collisions += 1
            events.append("collision")
            rewards["shooter"] += COLLISION_REWARD
            rewards["passer"] += COLLISION_REWARD
        ball_at = _POSITION(fld.ball._body)
        bx, by = ball_at.x, ball_at.y
        escaped = (
            abs(by) > fld.half_width + 0.2
            or abs(bx) > fld.half_length + self.profile.field.goal_depth + 0.2
        )
        if (fld.end_wall_hit and not self.scored) or escaped:
            events.append("out")
            done = done or self.scenario != "pass" or escaped
        if not done and self.step_count >= self.max_steps:
            events.append("timeout")
            done = True
        self.done = done
        observations, self.truth = self._observe(observe)
        return StepResult(observations, rewards, events, done, self.truth)

    # -- sensing ---------------------------------------------------------------------------
    def _truth(self) -> dict:
        fld = self.field
        b = fld.ball._body
        p, v = _POSITION(b), _VELOCITY(b)
        out: dict = {"t": self.t, "ball": {"x": p.x, "y": p.y, "vx": v.x, "vy": v.y}}
        for role, robot in fld.robots.items():
            body = robot.body._body
            p, v = _POSITION(body), _VELOCITY(body)
            out[role] = {
                "x": p.x,
                "y": p.y,
                "theta": _ANGLE(body),
                "vx": v.x,
                "vy": v.y,
                "omega": _ANGULAR_VELOCITY(body),
                "speed": robot.speed,
                "steer": robot.steer,
            }
        out["goal"] = self._goal_truth
        out["last_touch"] = fld.last_touch
        return out

    def _observe(self, roles=None) -> tuple[dict[str, Observation], dict]:
        truth = self._truth()
        rb = self.profile.ball.radius
        buf = self._points
        buf[:, 0, :2] = truth["ball"]["x"], truth["ball"]["y"]
        poses = [(truth[r]["x"], truth[r]["y"], truth[r]["theta"]) for r in ROLES]
        # both robots' box corners; camera i sees the other robot: x + cos * lx + (-sin) * ly
        # and y + sin * lx + cos * ly, on Python floats (16 corners: cheaper than numpy's
        # calls; numpy's cos/sin kept, as they may differ from math's in the last bit)
        cos, sin = np.cos([p[2] for p in poses]).tolist(), np.sin([p[2] for p in poses]).tolist()
        buf[::-1, 5:, :2] = [
            [[x + c * lx + -s * ly, y + s * lx + c * ly] for lx, ly in self._box_xy[i]]
            for i, ((x, y, _), c, s) in enumerate(zip(poses, cos, sin, strict=True))
        ]
        # the cameras' origins and rotations in one array (the rotations a view of it)
        frames = np.array(
            [
                [o, *rot]
                for o, rot in (self.cameras[r].pose_lists(*poses[i]) for i, r in enumerate(ROLES))
            ]
        )
        origins, rots = frames[:, 0], frames[:, 1:]
        pc = np.matmul(buf - origins[:, None, :], rots.transpose(0, 2, 1))
        depth = pc[..., 2:3]
        if depth.all():  # the usual case: no division by zero to silence (errstate costs more)
            uv = pc[..., :2] / depth * self._focal + self._centre
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                uv = pc[..., :2] / depth * self._focal + self._centre
        noise = self.profile.noise
        observations = {}
        for i, role in enumerate(ROLES):
            if roles is not None and role not in roles and not self.images:
                # nobody reads this camera: only its draws of the frame noise
                dropped = noise.drop_prob > 0 and self.rng.random() < noise.drop_prob
                if not dropped and noise.feature_sigma > 0:
                    self.rng.standard_normal(20)  # as _perturb
                continue
            cam = self.cameras[role]
            pci, uvi = pc[i], uv[i]
            ball = cam.ball(pci[0], uvi[0], rb, drawn=self.images)
            goal_poly = cam.polygon(pci[1:5], uvi[1:5])
            hull = cam.box(pci[5:], uvi[5:])
            robot_dist = 0.0
            # the robot's distance decides which of it and the ball hides the other, and the
            # drawing order: not needed without a ball in front and without images
            if hull is not None and (ball is not None or self.images):
                corners = pci[5:]
                centre = np.add.reduce(corners, axis=0) / len(corners)  # as .mean(axis=0)
                robot_dist = math.sqrt(float(centre @ centre))
            robot_in_front = ball is not None and robot_dist < ball[2]
            features = view_features(cam, ball, goal_poly, hull, robot_in_front)
            dropped = noise.drop_prob > 0 and self.rng.random() < noise.drop_prob
            if dropped:
                features = {t: {"visible": False} for t in features}
            elif noise.feature_sigma > 0:
                _perturb(features, noise.feature_sigma, self.rng)
            image = None
            if self.images:
                renderer = self.renderers[role]
                if dropped:
                    image = renderer.dropped()
                else:
                    items = [
                        (math.inf, COLOURS["goal"], goal_poly),
                        (robot_dist, COLOURS[_OTHER[role]], hull),
                    ]
                    if ball is not None:
                        items.append((ball[2], COLOURS["ball"], ball[3]))
                    image = renderer.render(origins[i], rots[i], items, self._render_rng)
            observations[role] = Observation(role, features, image, truth, dropped)
        return observations, truth

    def render_top_view(self, scale: float = 120.0, trails: dict | None = None) -> np.ndarray:
        """(H, W, 3) uint8 RGB top view of the field now (for docs and reports)."""
        truth = self.truth or self._truth()
        return top_view(
            self.profile, truth, scale=scale, trails=trails, cameras=self.profile.cameras
        )

    def camera_params(self) -> dict[str, dict]:
        """The hidden camera parameters per robot (for the log metadata, never for learners)."""
        return {r: self.cameras[r].params.hidden_params() for r in ROLES}


_LENGTH_KEYS = {"r", "h", "w"}


_NOISE_OFFSET = {"ball": 0, "goal": 4, "robot": 15}  # 4 + 11 + 5 = 20 feature values


def _perturb(features: dict, sigma: float, rng: np.random.Generator) -> None:
    """Pixel-level noise on visible features: positions and lengths +N(0, sigma), areas
    scaled by the relative perimeter error. One draw of 20 normals per frame (a fixed size,
    so the generator's stream does not depend on what is visible)."""
    noise = (rng.standard_normal(20) * sigma).tolist()
    for target, entry in features.items():
        if not entry.get("visible"):
            continue
        i = _NOISE_OFFSET[target]
        area = entry["area"]
        for k in entry:
            if k == "visible":
                continue
            e = noise[i]
            i += 1
            if k == "area":
                entry[k] = max(area * (1.0 + 2.0 * e / max(math.sqrt(area), 1.0)), 0.0)
            elif k in _LENGTH_KEYS:
                entry[k] = max(entry[k] + e, 0.0)
            else:
                entry[k] = entry[k] + e
