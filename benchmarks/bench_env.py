"""Throughput of gym_forceps on this machine, measured side by side in one process.

    MUJOCO_GL=egl python benchmarks/bench_env.py [--steps 600] [--distractors paper]

Prints control steps per second (physics + 64x64 render with shadows) for the approach task with 7-D
hold actions, for pick-and-place driven by the scripted expert, and the renderer alone.
"""

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from gym_forceps.env import ForcepsEnv  # noqa: E402
from gym_forceps.expert import ScriptedExpert  # noqa: E402


def bench_approach(steps: int, distractors: str, size: int) -> float:
    env = ForcepsEnv(task="approach", distractors=distractors, obs_height=size, obs_width=size)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    action = env.tool_tip_pose().astype(np.float32)
    start = time.perf_counter()
    for i in range(steps):
        if i % 100 == 0:
            env.reset(seed=i)
            action = env.tool_tip_pose().astype(np.float32)
        action[:3] += rng.uniform(-0.002, 0.002, size=3).astype(np.float32)
        env.step(action)
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


def bench_expert(steps: int, distractors: str, size: int) -> tuple[float, int, int]:
    env = ForcepsEnv(
        task="pick_place", action_dim=8, distractors=distractors, obs_height=size, obs_width=size
    )
    done_steps, episodes, successes = 0, 0, 0
    start = time.perf_counter()
    while done_steps < steps:
        obs, info = env.reset(seed=episodes)
        expert = ScriptedExpert(env, seed=episodes)
        expert.reset()
        while not expert.done:
            obs, _, _, _, info = env.step(expert.act(obs))
            done_steps += 1
        episodes += 1
        successes += int(info["is_success"])
    rate = done_steps / (time.perf_counter() - start)
    env.close()
    return rate, successes, episodes


def bench_render(frames: int, distractors: str, size: int) -> float:
    env = ForcepsEnv(distractors=distractors, obs_height=size, obs_width=size)
    env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(frames):
        env.render()
    rate = frames / (time.perf_counter() - start)
    env.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--distractors", default="paper", choices=["none", "paper", "strong"])
    args = parser.parse_args()
    approach = bench_approach(args.steps, args.distractors, args.size)
    expert, successes, episodes = bench_expert(args.steps, args.distractors, args.size)
    render = bench_render(args.steps, args.distractors, args.size)
    gl = os.environ["MUJOCO_GL"]
    print(f"image {args.size}x{args.size}, distractors={args.distractors}, MUJOCO_GL={gl}")
    print(f"approach (7-D actions):       {approach:7.1f} steps/s")
    print(f"pick_place with the expert:   {expert:7.1f} steps/s  ({successes}/{episodes} episodes placed)")
    print(f"render only:                  {render:7.1f} frames/s")


if __name__ == "__main__":
    main()
