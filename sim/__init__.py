"""The robot world of the paper's Sect. 6: a pybullet PeopleBot wandering in an office.

Importing :mod:`sim` registers the Gymnasium id ``growsnn/PeoplebotWander-v0``. Knows nothing
of the network; see docs/sim.md.
"""

from gymnasium.envs.registration import register, registry

from .config import SensorFault, WanderConfig
from .env import PeoplebotWanderEnv
from .mapfile import Cairn, MapFile, MapFormatError, load_map, parse_map
from .officegen import (
    TRAINING_WORLDS,
    VALIDATION_WORLDS,
    OfficeSpec,
    generate_office,
    require_training_world,
    training_worlds,
    validation_worlds,
    world_split,
)
from .resolve import resolve_world
from .rewards import (
    REWARDS,
    RewardConfig,
    RewardFunction,
    RewardInput,
    RewardOutput,
    Run1Reward,
    Run2Reward,
    Run3Reward,
    make_reward,
)
from .robot import DriveLimits
from .vector import PeoplebotWanderVectorEnv
from .worlds import Box, Segment, World, office_world

ENV_ID = "growsnn/PeoplebotWander-v0"

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="sim.env:PeoplebotWanderEnv",
        max_episode_steps=WanderConfig().max_cycles,
    )

__all__ = [
    "ENV_ID",
    "REWARDS",
    "TRAINING_WORLDS",
    "VALIDATION_WORLDS",
    "Box",
    "Cairn",
    "DriveLimits",
    "MapFile",
    "MapFormatError",
    "OfficeSpec",
    "PeoplebotWanderEnv",
    "PeoplebotWanderVectorEnv",
    "RewardConfig",
    "RewardFunction",
    "RewardInput",
    "RewardOutput",
    "Run1Reward",
    "Run2Reward",
    "Run3Reward",
    "SensorFault",
    "Segment",
    "WanderConfig",
    "World",
    "generate_office",
    "load_map",
    "make_reward",
    "office_world",
    "parse_map",
    "require_training_world",
    "resolve_world",
    "training_worlds",
    "validation_worlds",
    "world_split",
]
