"""The soccer world of the paper's section 6: pymunk physics, robot cameras, profiles, Gym env.

Heavy (pymunk, OpenCV): the CLI imports it only inside the commands that need it.
"""

from vslearn.world import gym_env  # noqa: E402,F401  (registers the Gymnasium ids)
from vslearn.world.behaviours import BEHAVIOURS, Behaviour, make_behaviour, register_behaviour
from vslearn.world.profiles import ROLES, WorldProfile, list_profiles, load_world_profile
from vslearn.world.scenarios import SCENARIOS
from vslearn.world.world import DT, EVENTS, Observation, SoccerWorld, StepResult

__all__ = [
    "BEHAVIOURS",
    "Behaviour",
    "DT",
    "EVENTS",
    "Observation",
    "ROLES",
    "SCENARIOS",
    "SoccerWorld",
    "StepResult",
    "WorldProfile",
    "list_profiles",
    "load_world_profile",
    "make_behaviour",
    "register_behaviour",
]
