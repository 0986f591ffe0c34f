"""MuJoCo forceps tasks for LeRobot: gym_forceps/ForcepsApproach-v0 and gym_forceps/ForcepsPickPlace-v0."""

import os

# Headless offscreen rendering; must be set before mujoco is imported (by gym_forceps.env).
os.environ.setdefault("MUJOCO_GL", "egl")

from gymnasium.envs.registration import register  # noqa: E402

register(
    id="gym_forceps/ForcepsApproach-v0",
    entry_point="gym_forceps.env:ForcepsEnv",
    max_episode_steps=100,
    nondeterministic=False,
    kwargs={"task": "approach"},
)

register(
    id="gym_forceps/ForcepsPickPlace-v0",
    entry_point="gym_forceps.env:ForcepsEnv",
    max_episode_steps=250,
    nondeterministic=False,
    kwargs={"task": "pick_place"},
)
