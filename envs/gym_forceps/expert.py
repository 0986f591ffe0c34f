"""Scripted four-phase pick-and-place demonstrator (approach, grasp, transport, place).

Plans the whole episode at `reset()` from the privileged sphere and place positions and the tool's start
pose, as smooth absolute tool-tip poses: cubic Bezier paths timed by a minimum-jerk profile, orientation by
slerp, gripper opening by a cosine ease. Its own RNG varies path curvature, durations, heights and a small
orientation offset per episode.
"""

import numpy as np

from gym_forceps import constants as C
from gym_forceps.geometry import axis_angle_quat, canonical_quat, quat_mul, quat_to_mat, slerp
from gym_forceps.tasks import tool_default_quat

PHASES = ("approach", "grasp", "transport", "place", "done")
# m: after reaching the sphere centre, slide on along the shaft so the sphere sits between the jaw pads.
GRASP_ADVANCE = 0.006
# Control steps of the approach: the range of the default recordings (1.6-2.1 s at 18 Hz).
APPROACH_STEPS = (28, 37)


def validate_approach_steps(steps) -> tuple[int, int]:
    """[low, high] as a tuple of ints, or a ValueError that says what is wrong with it."""
    if len(steps) != 2 or any(int(v) != v for v in steps) or not 2 <= steps[0] <= steps[1]:
        raise ValueError(
            f"approach_steps must be two whole numbers [low, high] with 2 <= low <= high, got {list(steps)}"
        )
    return int(steps[0]), int(steps[1])


def min_jerk(n: int) -> np.ndarray:
    """n samples (excluding 0, including 1) of the minimum-jerk profile 10t^3 - 15t^4 + 6t^5."""
    t = np.arange(1, n + 1) / n
    return t**3 * (10 - 15 * t + 6 * t**2)


def bezier(p0, p1, p2, p3, s: np.ndarray) -> np.ndarray:
    """Cubic Bezier points at parameters s (n,) -> (n, 3)."""
    s = s[:, None]
    return (1 - s) ** 3 * p0 + 3 * (1 - s) ** 2 * s * p1 + 3 * (1 - s) * s**2 * p2 + s**3 * p3


class ScriptedExpert:
    """Absolute-pose demonstrator for `ForcepsEnv(task="pick_place", action_dim=8)` (the unwrapped env).

    `right_side_bias=True` reproduces the paper's demonstrations with the right-hand manipulator: the
    approach always comes in from the image-right (+x) side of the target.

    `approach_variation` scales how far the approach's random draws (duration, the path's sideways swing and
    its control points) stray from the middle of their ranges: 1 draws them over the whole range, 0 gives
    every episode the same path shape from its start pose to the sphere. The RNG is drawn from identically
    at every value, so episodes of one seed differ only in the approach path.

    `approach_steps` is the range [low, high] the approach's duration in control steps is drawn from. The
    grasp starts when the tool arrives, so with a narrow range arrival and elapsed time coincide in every
    episode and a policy can learn to stop after so many steps instead of at the sphere; a wide range
    leaves arrival as the only cue.
    """

    def __init__(
        self,
        env,
        seed: int | None = None,
        right_side_bias: bool = False,
        approach_variation: float = 1.0,
        approach_steps: tuple[int, int] = APPROACH_STEPS,
    ):
        if not 0.0 <= approach_variation <= 1.0:
            raise ValueError(f"approach_variation must be in [0, 1], got {approach_variation}")
        self.env = env
        self.rng = np.random.default_rng(seed)
        self.right_side_bias = right_side_bias
        self.approach_variation = approach_variation
        self.approach_steps = validate_approach_steps(approach_steps)
        self.phase, self.done = "done", True
        self._plan = np.zeros((0, 8), dtype=np.float32)
        self._phases: list[str] = []
        self._t = 0

    def reset(self) -> None:
        """Plan a new episode; call after `env.reset()`."""
        rng = self.rng
        start = self.env.tool_tip_pose()
        sphere, place = self.env.sphere_position(), self.env.place_position()
        q0 = start[3:]
        wobble = axis_angle_quat(rng.normal(size=3), np.deg2rad(rng.uniform(0, 4)))
        q_work = canonical_quat(quat_mul(wobble, tool_default_quat()))
        segments = []

        # Approach: curved path ending at the sphere centre, jaws open.
        def draw(low, high):
            return self._towards_middle(rng.uniform(low, high), low, high)

        low, high = self.approach_steps
        n = round(self._towards_middle(int(rng.integers(low, high + 1)), low, high))
        side = draw(0.025, 0.045) if self.right_side_bias else draw(-0.03, 0.03)
        p0, p3 = start[:3], sphere
        p1 = p0 + (p3 - p0) / 3 + np.array([draw(-0.015, 0.015), draw(-0.015, 0.015), 0.005])
        if self.right_side_bias:
            p1[0] = max(p1[0], p3[0] + 0.02)
        p2 = p3 + np.array([side, draw(-0.008, 0.008), draw(0.015, 0.03)])
        s = min_jerk(n)
        segments.append(("approach", bezier(p0, p1, p2, p3, s), slerp(q0, q_work, s), np.ones(n)))
        segments.append(self._hold("approach", p3, q_work, 1.0, int(rng.integers(2, 5))))

        # Grasp: slide on along the shaft so the sphere sits between the jaw pads, close, hold.
        shaft = quat_to_mat(q_work)[:, 2]
        grasp_tip = np.maximum(sphere - GRASP_ADVANCE * shaft, C.WORKSPACE_LOW)
        s = min_jerk(6)
        segments.append(("grasp", p3 + s[:, None] * (grasp_tip - p3), np.tile(q_work, (6, 1)), np.ones(6)))
        n = int(rng.integers(6, 9))
        segments.append(("grasp", np.tile(grasp_tip, (n, 1)), np.tile(q_work, (n, 1)), _ease(1.0, 0.0, n)))
        segments.append(self._hold("grasp", grasp_tip, q_work, 0.0, int(rng.integers(5, 8))))

        # Transport: lift, carry to above the place location.
        offset = grasp_tip - sphere  # tip relative to the held sphere, kept while carrying
        place_tip = np.maximum(place + offset, C.WORKSPACE_LOW)
        hover = place_tip + np.array([0.0, 0.0, 0.015])
        lift = rng.uniform(0.03, 0.045)
        n = int(rng.integers(44, 55))
        s = min_jerk(n)
        path = bezier(grasp_tip, grasp_tip + [0, 0, lift], hover + [0, 0, lift - 0.015], hover, s)
        segments.append(("transport", path, np.tile(q_work, (n, 1)), np.zeros(n)))

        # Place: lower, open, retreat up the shaft.
        n = int(rng.integers(10, 14))
        s = min_jerk(n)
        lower = hover + s[:, None] * (place_tip - hover)
        segments.append(("place", lower, np.tile(q_work, (n, 1)), np.zeros(n)))
        segments.append(self._hold("place", place_tip, q_work, 0.0, 2))
        segments.append(("place", np.tile(place_tip, (6, 1)), np.tile(q_work, (6, 1)), _ease(0.0, 1.0, 6)))
        n = int(rng.integers(12, 16))
        s = min_jerk(n)
        retreat = place_tip + 0.03 * shaft + np.array([0.0, 0.0, 0.015])
        up = place_tip + s[:, None] * (retreat - place_tip)
        segments.append(("place", up, np.tile(q_work, (n, 1)), np.ones(n)))
        segments.append(self._hold("place", retreat, q_work, 1.0, int(rng.integers(2, 5))))

        rows = [np.column_stack([p, q, g]) for _, p, q, g in segments]
        self._plan = np.concatenate(rows, axis=0).astype(np.float32)
        self._phases = [name for name, p, _, _ in segments for _ in range(len(p))]
        self._t = 0
        self.phase, self.done = self._phases[0], False

    @property
    def num_steps(self) -> int:
        """Planned length of the episode (control steps, excluding the final 'done' hold)."""
        return len(self._plan)

    def act(self, obs=None) -> np.ndarray:
        """Next absolute command (x, y, z, qw, qx, qy, qz, gripper) as float32 (8,)."""
        if self._t >= len(self._plan):
            self.phase, self.done = "done", True
            return self._plan[-1].copy()
        action = self._plan[self._t].copy()
        self.phase = self._phases[self._t]
        self._t += 1
        if self._t == len(self._plan):  # the last planned command: the episode is complete once executed
            self.phase, self.done = "done", True
        return action

    def _towards_middle(self, value, low: float, high: float):
        """A draw from [low, high] moved towards the range's middle by `approach_variation`; exactly the
        draw at 1, so the default recordings are unchanged."""
        if self.approach_variation == 1.0:
            return value
        middle = (low + high) / 2
        return middle + self.approach_variation * (value - middle)

    @staticmethod
    def _hold(phase: str, pos, quat, grip: float, n: int):
        return phase, np.tile(pos, (n, 1)), np.tile(quat, (n, 1)), np.full(n, grip)


def _ease(a: float, b: float, n: int) -> np.ndarray:
    """Cosine ease from a to b over n steps (excluding a, including b)."""
    t = np.arange(1, n + 1) / n
    return a + (b - a) * 0.5 * (1 - np.cos(np.pi * t))
