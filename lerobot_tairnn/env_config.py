"""LeRobot env type `forceps`: lets `lerobot-train` / `lerobot-eval` build the gym_forceps envs."""

from dataclasses import dataclass, field

import gym_forceps  # noqa: F401  (forkserver workers re-import this module: it registers the gym ids)
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGE, OBS_STATE

from lerobot_tairnn.cli import ConfigError

# Time limits of the registered gym ids; kept here so `max_episode_steps` follows `--env.task`.
EPISODE_STEPS_BY_TASK = {"ForcepsApproach-v0": 100, "ForcepsPickPlace-v0": 250}
STATE_DIM = 7  # tool-tip position (m, robot base frame) + unit quaternion (w, x, y, z)


def check_hide_tool_from_step(value: int | None, flag: str = "--env.hide_tool_from_step") -> None:
    """Refuse a negative `hide_tool_from_step` when the command is parsed, naming its flag, rather than when
    the env is built (after a policy has loaded, or a whole training has run)."""
    if value is not None and value < 0:
        raise ConfigError(f"{flag} must be a control step >= 0 (or unset: never hide the tool), got {value}")


def check_hide_tool_until_step(from_step: int | None, until_step: int | None, prefix: str = "--env.") -> None:
    """Refuse a `hide_tool_until_step` without a `hide_tool_from_step` before it, naming both flags."""
    if until_step is None:
        return
    if from_step is None:
        raise ConfigError(
            f"{prefix}hide_tool_until_step={until_step} needs {prefix}hide_tool_from_step, the step the tool "
            f"leaves the frames (e.g. {prefix}hide_tool_from_step=10 "
            f"{prefix}hide_tool_until_step={until_step})"
        )
    if until_step <= from_step:
        raise ConfigError(
            f"{prefix}hide_tool_until_step={until_step} must come after {prefix}hide_tool_from_step="
            f"{from_step}: the tool is hidden over the steps from the one up to (not including) the other"
        )


@dataclass(frozen=True)
class ToolHiddenWindow:
    """The control steps whose frames leave the tool out: from `from_step` up to, not including,
    `until_step` (None: to the trial's end). The env's `hide_tool_from_step` / `hide_tool_until_step`, as one
    value the pipelines' `--hide_tool_windows` can list several of."""

    from_step: int
    until_step: int | None = None

    def __post_init__(self):
        check_hide_tool_from_step(self.from_step)
        check_hide_tool_until_step(self.from_step, self.until_step)

    @classmethod
    def parse(cls, text: str, flag: str = "--hide_tool_windows") -> "ToolHiddenWindow":
        """`"20"`: from step 20 on; `"0-20"`: steps 0 to 19, the tool back from step 20."""
        first, _, until = str(text).partition("-")
        try:
            return cls(int(first), int(until) if until else None)
        except ValueError as err:
            detail = f" ({err})" if isinstance(err, ConfigError) else ""
            raise ConfigError(
                f"{flag}: {text!r} is not a window of control steps{detail}; give N (the tool hidden from "
                "step N on) or N-M (hidden over steps N to M - 1), e.g. 0 0-20 20"
            ) from None

    @classmethod
    def of_table(cls, table: dict) -> "ToolHiddenWindow | None":
        """The window an evaluation's table1.json or run_info.json, or a recording's camera_info.json "env",
        was made with; None: the tool in view."""
        step = table.get("hide_tool_from_step")
        return None if step is None else cls(step, table.get("hide_tool_until_step"))

    @property
    def tag(self) -> str:
        """`"20"` or `"0-20"`, as `parse` reads it: the suffix of the pipelines' folders."""
        return str(self.from_step) if self.until_step is None else f"{self.from_step}-{self.until_step}"

    @property
    def steps_text(self) -> str:
        """`"from step 20"` or `"steps 0-19"`."""
        if self.until_step is None:
            return f"from step {self.from_step}"
        return f"steps {self.from_step}-{self.until_step - 1}"

    @property
    def phrase(self) -> str:
        """`"from step 20"` or `"over steps 0-19"`, after "the tool hidden"."""
        return self.steps_text if self.until_step is None else f"over {self.steps_text}"

    def env_flags(self, prefix: str = "--env.") -> list[str]:
        """The evaluator's (or recorder's) flags for this window."""
        flags = [f"{prefix}hide_tool_from_step={self.from_step}"]
        return (
            flags if self.until_step is None else [*flags, f"{prefix}hide_tool_until_step={self.until_step}"]
        )


@EnvConfig.register_subclass("forceps")
@dataclass
class ForcepsEnvConfig(EnvConfig):
    """The MuJoCo forceps scene of `gym_forceps`, seen through a fixed endoscope.

    Args:
        task: gym id inside the `gym_forceps` namespace: `ForcepsApproach-v0` (the paper's evaluation task,
            100 steps) or `ForcepsPickPlace-v0` (the full approach, grasp, transport, place task).
        fps: control rate in Hz; the paper's robot ran at about 18 Hz.
        episode_length: time limit in control steps; None takes the task's own (100 or 250).
        observation_height: endoscope image height in pixels (the paper uses 64).
        observation_width: endoscope image width in pixels (the paper uses 64).
        distractors: visual disturbances, "none", "paper" (tool shadow, glare, light variation) or
            "strong" (adds moving lights, extra shadows, blood-like patches and distractor objects).
        action_dim: 7 for the absolute next tool pose (the paper's action), 8 to add a gripper opening.
        hide_tool_from_step: from this control step on (0: from the first frame) the frames leave the tool
            and its shadow out, as when it leaves the endoscope's view, while it still acts and `agent_pos`
            still reports it: a test of what a policy takes from the robot's own position. None (the default)
            always shows it.
        hide_tool_until_step: with hide_tool_from_step, the step from which the frames show the tool again,
            so it is hidden over the steps in between only; None (the default) hides it to the end.
    """

    task: str | None = "ForcepsApproach-v0"
    fps: int = 18
    episode_length: int | None = None
    observation_height: int = 64
    observation_width: int = 64
    distractors: str = "paper"
    action_dim: int = 7
    render_mode: str = "rgb_array"
    hide_tool_from_step: int | None = None
    hide_tool_until_step: int | None = None
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(
        default_factory=lambda: {ACTION: ACTION, "agent_pos": OBS_STATE, "pixels": OBS_IMAGE}
    )

    def __post_init__(self):
        if self.task not in EPISODE_STEPS_BY_TASK:
            raise ValueError(
                f"--env.task={self.task!r} is not a forceps task; use one of {sorted(EPISODE_STEPS_BY_TASK)}."
            )
        if self.action_dim not in (7, 8):
            raise ValueError(
                f"--env.action_dim must be 7 (pose) or 8 (pose + gripper), got {self.action_dim}."
            )
        check_hide_tool_from_step(self.hide_tool_from_step)
        check_hide_tool_until_step(self.hide_tool_from_step, self.hide_tool_until_step)
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(self.action_dim,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,)),
            "pixels": PolicyFeature(
                type=FeatureType.VISUAL, shape=(self.observation_height, self.observation_width, 3)
            ),
        }

    @property
    def max_episode_steps(self) -> int:
        return self.episode_length or EPISODE_STEPS_BY_TASK[self.task]

    @property
    def gym_kwargs(self) -> dict:
        return {
            "obs_height": self.observation_height,
            "obs_width": self.observation_width,
            "fps": float(self.fps),
            "distractors": self.distractors,
            "action_dim": self.action_dim,
            "render_mode": self.render_mode,
            "hide_tool_from_step": self.hide_tool_from_step,
            "hide_tool_until_step": self.hide_tool_until_step,
            "max_episode_steps": self.max_episode_steps,
        }
