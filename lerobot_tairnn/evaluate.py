"""`lerobot-tairnn-eval`: the paper's approach-task evaluation (Sec. III-C/E, Table I) of one checkpoint.

Five initial areas I-V x `--eval.trials_per_area` trials, `--env.steps` control steps each, one policy
inference per step. Trials run batched: `--eval.batch_size` envs are stepped side by side and the policy
sees them as one batch (its recurrent state is per batch row; `policy.reset()` starts every batch).

Example:
    lerobot-tairnn-eval --policy.path=outputs/train/tairnn/checkpoints/last/pretrained_model \
        --output_dir=outputs/eval/tairnn --eval.trials_per_area=3 --env.distractors=paper --save_frames=true

Writes to `--output_dir`:
    table1.json   {"model", "checkpoint", "distractors", "hide_tool_from_step" (None: the tool in view),
                   "hide_tool_until_step" (None: hidden to the end),
                   "areas": {"I": summary, ...}, "overall": summary,
                   "attention": spread, "trials": [trial, ...]}; summary = {"min_distance_mm": {"mean", "sd"},
                   "steps_to_min": {"mean", "sd"}, "success_rate", "n"}; spread = how far each attention
                   point follows the scene, and how many never do (`trial_stats.attention_spread`).
    table1.md     the same numbers in the paper's Table I layout.
    run_info.json the settings, wall time and speed of the run.
    frames/<area>.npz  (with --save_frames) the first trial of each area: camera frames, attention points
                   and raw attention maps per step, for `lerobot-tairnn-figures`. Plain arrays: load with
                   `np.load(path, allow_pickle=False)`.

Per-trial arrays have one row per control step t = 1..steps (the state after the t-th action), except the
attention points, whose row t-1 comes from the frame the policy saw before that action; `initial_*` hold
the state right after `reset()`. Steps to minimum distance count from that initial state (0 = never got
closer than the start).
"""

import contextlib
import json
import logging
import os
import platform
import re
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from lerobot_tairnn import trial_stats  # noqa: E402
from lerobot_tairnn.cli import ConfigError, parse_config  # noqa: E402
from lerobot_tairnn.env_config import check_hide_tool_from_step, check_hide_tool_until_step  # noqa: E402
from lerobot_tairnn.trial_stats import AREAS  # noqa: E402

GYM_ID = "gym_forceps/ForcepsApproach-v0"
DISTRACTOR_LEVELS = ("none", "paper", "strong")


@dataclass
class PolicyArgs:
    """Which checkpoint to evaluate.

    Args:
        path: a checkpoint folder (`<train output>/checkpoints/last/pretrained_model`) or a Hub repo id.
        device: torch device for inference; the paper's model is small, the CPU is enough.
        use_amp: run inference under `torch.autocast` (bfloat16 on CPU), as the stock lerobot-eval does for
            a checkpoint trained with `--policy.use_amp=true`. None follows the checkpoint's config, so both
            evaluators compute the same actions; false forces fp32.
        query_position: TAIRNN only: what the queries read instead of the checkpoint's setting ("constant":
            the centre of the data's positions whatever the tool does, the ablation of the paper's
            state-conditioned query; see TAIRNNConfig). None keeps the checkpoint's. run_info.json records it.
    """

    path: str | None = None
    device: str = "cpu"
    use_amp: bool | None = None
    query_position: str | None = None


@dataclass
class EnvArgs:
    """The evaluation scene; image size and action size follow the checkpoint.

    Args:
        distractors: visual disturbances: "none", "paper" (tool shadow, glare, light changes) or "strong".
        steps: control steps per trial (the paper's 100; smaller only for quick tests).
        fps: control rate in Hz the env simulates (the paper's ~18 Hz recording rate).
        hide_tool_from_step: from this control step on (0: from the first frame) the frames leave the tool
            and its shadow out while the state still reports its pose, as when it leaves the endoscope's
            view: what a policy does with only the robot's own position to tell it where the tool is. None
            (the default) always shows it. table1.json and run_info.json record it.
        hide_tool_until_step: with hide_tool_from_step, the step from which the frames show the tool again
            (hidden over the steps in between only); None (the default) hides it to the end.
    """

    distractors: str = "paper"
    steps: int = 100
    fps: float = 18.0
    hide_tool_from_step: int | None = None
    hide_tool_until_step: int | None = None


@dataclass
class EvalArgs:
    """How many trials and how they are batched.

    Args:
        trials_per_area: trials per initial area I-V (the paper's 3).
        batch_size: envs stepped together with one batched policy call per step (at most the number of
            trials; 5 runs one round of the five areas at a time).
        torch_threads: torch intra-op threads during the run. 1 is fastest here: the per-step tensors are
            tiny, and more threads only contend with the renderer (measured 35x slower image conversion
            with 2 threads on a busy 2-core machine). 0 keeps torch's own setting.
    """

    trials_per_area: int = 3
    batch_size: int = 5
    torch_threads: int = 1


@dataclass
class ForcepsEvalConfig:
    """`lerobot-tairnn-eval` flags.

    Args:
        output_dir: where table1.json, table1.md, run_info.json and frames/ go.
        seed: base seed; trial seeds derive from it alone (`trial_stats.trial_seed`), so every model
            evaluated with the same seed faces the same initial conditions.
        save_frames: also store frames and attention maps of the first trial per area (for the figures).
    """

    policy: PolicyArgs = field(default_factory=PolicyArgs)
    env: EnvArgs = field(default_factory=EnvArgs)
    eval: EvalArgs = field(default_factory=EvalArgs)
    output_dir: Path | None = None
    seed: int = 0
    save_frames: bool = False


@dataclass
class TrialSpec:
    """One trial to run: its initial area, index within the area and env seed."""

    area: str
    trial_index: int
    seed: int


def trial_specs(trials_per_area: int, seed: int) -> list[TrialSpec]:
    """All trials, round by round (round r holds trial r of every area), with their derived seeds."""
    return [
        TrialSpec(area, r, trial_stats.trial_seed(seed, a, r))
        for r in range(trials_per_area)
        for a, area in enumerate(AREAS)
    ]


# ---------------------------------------------------------------------------------------------------------
# Loading a checkpoint.


class CheckpointError(ValueError):
    """A checkpoint that is missing or does not fit the forceps env; the message says how to fix it."""


_HUB_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[\w.-]+$")


def resolve_checkpoint(path: str | None) -> str:
    """Check that `path` is a checkpoint folder with a config.json, or looks like a Hub id."""
    if not path:
        raise CheckpointError(
            "--policy.path is required: a folder like <train output>/checkpoints/last/pretrained_model "
            "or a Hub repo id (owner/name)."
        )
    local = Path(path)
    if local.exists():
        if not (local / "config.json").is_file():
            hint = ""
            if (local / "checkpoints" / "last" / "pretrained_model").is_dir():
                hint = f" Did you mean {local / 'checkpoints' / 'last' / 'pretrained_model'}?"
            raise CheckpointError(f"--policy.path={path} has no config.json, so it is no checkpoint.{hint}")
        return str(local)
    if _HUB_ID.match(path) and not path.startswith((".", "/")):
        return path
    raise CheckpointError(
        f"--policy.path={path} does not exist. Train first (lerobot-train ... --output_dir=OUT) and pass "
        "OUT/checkpoints/last/pretrained_model, or pass a Hub repo id (owner/name)."
    )


def env_policy_features(height: int, width: int, action_dim: int, state_dim: int = 7) -> dict[str, tuple]:
    """Feature names and shapes the forceps env gives a policy after `preprocess_observation`."""
    return {
        "observation.image": (3, height, width),
        "observation.state": (state_dim,),
        "action": (action_dim,),
    }


def env_shape_from_config(cfg: Any) -> dict[str, int]:
    """Image size and action size for the env, read from a policy config's features.

    Raises CheckpointError naming the feature when the checkpoint wants something the env cannot give.
    """
    inputs = dict(getattr(cfg, "input_features", {}) or {})
    outputs = dict(getattr(cfg, "output_features", {}) or {})
    image = inputs.get("observation.image")
    if image is None:
        visual = [k for k, f in inputs.items() if str(getattr(f, "type", "")).endswith("VISUAL")]
        raise CheckpointError(
            f"The checkpoint has no 'observation.image' input (its image inputs: {visual or 'none'}); the "
            "forceps env gives one camera as 'observation.image'. Train on a dataset recorded with "
            "lerobot-tairnn-record, or rename the camera with --rename_map when training."
        )
    if len(image.shape) != 3 or image.shape[0] != 3:
        raise CheckpointError(
            f"The checkpoint's 'observation.image' has shape {tuple(image.shape)}; the forceps env gives "
            "RGB (3, H, W). Retrain on a forceps dataset."
        )
    action = outputs.get("action")
    action_dim = int(action.shape[0]) if action is not None else 7
    if action_dim not in (7, 8):
        raise CheckpointError(
            f"The checkpoint's 'action' has {action_dim} dims; the forceps env takes 7 (tool pose) or 8 "
            "(pose + gripper). Retrain on a forceps dataset."
        )
    return {"height": int(image.shape[1]), "width": int(image.shape[2]), "action_dim": action_dim}


def check_features(cfg: Any, env_features: dict[str, tuple]) -> None:
    """Raise CheckpointError if a policy input/output is missing from the env or has another shape."""
    wanted = {
        **dict(getattr(cfg, "input_features", {}) or {}),
        **dict(getattr(cfg, "output_features", {}) or {}),
    }
    for name, feature in wanted.items():
        if name not in env_features:
            raise CheckpointError(
                f"The checkpoint expects feature '{name}', which the forceps env does not provide (it gives "
                f"{sorted(env_features)}). Retrain on a dataset recorded with lerobot-tairnn-record, or "
                "drop that feature from the policy's input_features."
            )
        if tuple(feature.shape) != tuple(env_features[name]):
            raise CheckpointError(
                f"The checkpoint's feature '{name}' has shape {tuple(feature.shape)} but the forceps env "
                f"gives {tuple(env_features[name])}. Retrain on data recorded with matching settings."
            )


@contextlib.contextmanager
def temporary_folder_of_its_own():
    """Point Python's temporary folder at a fresh one for the block and delete it afterwards.

    LeRobot 0.6.1 copies every saved config it parses to a `tmp*.json` there and never deletes it, so each
    evaluator run, analysis script and `from_pretrained` left files behind in /tmp.
    """
    previous = tempfile.tempdir
    with tempfile.TemporaryDirectory(prefix="lerobot-tairnn-") as folder:
        tempfile.tempdir = folder
        try:
            yield
        finally:
            tempfile.tempdir = previous


def load_policy(
    path: str, device: str = "cpu", overrides: dict[str, Any] | None = None
) -> tuple[Any, Callable, Callable, Any]:
    """Load (policy, preprocessor, postprocessor, config) from a checkpoint folder or Hub id, with the config
    fields in `overrides` set before the policy is built."""
    with temporary_folder_of_its_own():
        return _load_policy(path, device, overrides)


def _load_policy(
    path: str, device: str, overrides: dict[str, Any] | None
) -> tuple[Any, Callable, Callable, Any]:
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    import lerobot_tairnn  # noqa: F401  (registers the sarnn/tairnn types)

    path = resolve_checkpoint(path)
    cfg = PreTrainedConfig.from_pretrained(path)
    cfg.device = device
    for name, value in (overrides or {}).items():
        if not hasattr(cfg, name):
            raise CheckpointError(
                f"--policy.{name} does not apply to {path}: it is a {cfg.type} checkpoint, whose config has no "
                f"{name}. Drop the flag for it."
            )
        setattr(cfg, name, value)
    if overrides:
        cfg.__post_init__()  # the same checks as a config given by flag at training
    policy = get_policy_class(cfg.type).from_pretrained(path, config=cfg)
    policy.to(device)
    policy.eval()
    # Evaluation and the analyses only run the weights that act; folding a weight average into `policy.model`
    # lets every tool that reads the model see those.
    policy.use_averaged_weights()
    preprocessor, postprocessor = make_pre_post_processors(
        cfg, pretrained_path=path, preprocessor_overrides={"device_processor": {"device": device}}
    )
    return policy, preprocessor, postprocessor, cfg


# ---------------------------------------------------------------------------------------------------------
# Running trials.


def make_envs(
    n: int,
    distractors: str,
    steps: int,
    height: int = 64,
    width: int = 64,
    fps: float = 18.0,
    action_dim: int = 7,
    hide_tool_from_step: int | None = None,
    hide_tool_until_step: int | None = None,
) -> list:
    """`n` independent forceps approach envs (plain gym envs: each is reset with its own area and seed)."""
    import gym_forceps  # noqa: F401  (registers the gym ids)
    import gymnasium as gym

    if distractors not in DISTRACTOR_LEVELS:
        raise ValueError(f"--env.distractors must be one of {DISTRACTOR_LEVELS}, got {distractors!r}")
    return [
        gym.make(
            GYM_ID,
            obs_height=height,
            obs_width=width,
            fps=fps,
            distractors=distractors,
            action_dim=action_dim,
            max_episode_steps=steps,
            hide_tool_from_step=hide_tool_from_step,
            hide_tool_until_step=hide_tool_until_step,
        )
        for _ in range(n)
    ]


def _identity(x):
    return x


def _stack(observations: Sequence[dict]) -> dict[str, np.ndarray]:
    return {k: np.stack([o[k] for o in observations]) for k in observations[0]}


def _attention(policy: Any) -> tuple[np.ndarray | None, np.ndarray | None]:
    attention = getattr(policy, "last_attention", None)
    if not attention:
        return None, None
    points = attention.get("points")
    maps = attention.get("maps")
    points = points.detach().float().cpu().numpy() if points is not None else None
    maps = maps.detach().float().cpu().numpy() if maps is not None else None
    return points, maps


def image_fraction(env: Any, points_base: np.ndarray) -> np.ndarray:
    """Image positions (n, 2) of base-frame points as (x, y) fractions of the frame's width and height,
    the convention of the attention points."""
    u, v, _ = env.unwrapped.project_to_image(points_base)
    height, width = env.unwrapped.obs_height, env.unwrapped.obs_width
    return np.stack((u / width, v / height), axis=-1)


def _initial_distance_mm(env: Any, obs: dict, info: dict) -> float:
    if "distance_mm" in info:
        return float(info["distance_mm"])
    sphere = np.asarray(env.unwrapped.sphere_position(), dtype=float)
    return float(np.linalg.norm(np.asarray(obs["agent_pos"][:3], dtype=float) - sphere) * 1000.0)


def run_batch(
    policy: Any,
    envs: Sequence[Any],
    specs: Sequence[TrialSpec],
    steps: int,
    preprocessor: Callable = _identity,
    postprocessor: Callable = _identity,
    env_preprocessor: Callable = _identity,
    env_postprocessor: Callable = _identity,
    keep_frames: Sequence[bool] | None = None,
    use_amp: bool = False,
    device: str = "cpu",
) -> tuple[list[dict], dict[int, dict[str, np.ndarray]]]:
    """Run the trials `specs` side by side in `envs[:len(specs)]`, the stock `rollout()` step sequence.

    Per step: `preprocess_observation` -> add "task" -> env_preprocessor -> preprocessor ->
    `policy.select_action` (under autocast with `use_amp`, as lerobot-eval) -> postprocessor ->
    env_postprocessor -> numpy -> `env.step` for each env.
    A trial that terminates early is no longer stepped; its rows are padded with its last state.
    The envs are plain gym envs, not a `SyncVectorEnv`: a vector env's `reset(options=...)` hands the same
    options to every sub-env, and each trial here needs its own `initial_area`.

    Returns the trial records (JSON-ready) and, for each batch index with `keep_frames`, the arrays for
    `frames/<area>.npz`.
    """
    from lerobot.envs.utils import preprocess_observation
    from lerobot.utils.constants import ACTION

    n = len(specs)
    envs = envs[:n]
    keep_frames = list(keep_frames) if keep_frames is not None else [False] * n

    device_type = torch.device(device).type
    policy.reset()
    observations, initial = [], []
    for env, spec in zip(envs, specs, strict=True):
        obs, info = env.reset(seed=spec.seed, options={"initial_area": spec.area})
        observations.append(obs)
        initial.append(
            {
                "tool_tip_m": np.asarray(obs["agent_pos"][:3], dtype=float),
                "distance_mm": _initial_distance_mm(env, obs, info),
                "sphere_m": np.asarray(env.unwrapped.sphere_position(), dtype=float),
                "tool_in_view": bool(info.get("tool_in_view", True)),
            }
        )

    tip = np.zeros((n, steps, 3))
    distance = np.zeros((n, steps))
    in_view = np.zeros((n, steps), dtype=bool)
    success_any = np.array([d["distance_mm"] <= trial_stats.SUCCESS_RADIUS_MM for d in initial])
    env_min = [None] * n
    env_steps_to_min = [None] * n
    points_per_step: list[np.ndarray | None] = []
    frames = {i: [] for i in range(n) if keep_frames[i]}
    maps_per_step = {i: [] for i in range(n) if keep_frames[i]}
    done = np.zeros(n, dtype=bool)
    last_row = [None] * n

    for t in range(steps):
        batch_obs = _stack(observations)
        for i in frames:
            frames[i].append(batch_obs["pixels"][i].copy())
        batch = preprocess_observation(batch_obs)
        batch["task"] = [env.unwrapped.task_description for env in envs]
        batch = env_preprocessor(batch)
        batch = preprocessor(batch)
        with torch.inference_mode(), torch.autocast(device_type=device_type, enabled=use_amp):
            action = policy.select_action(batch)
        points, maps = _attention(policy)
        points_per_step.append(points)
        for i in maps_per_step:
            if maps is not None:
                maps_per_step[i].append(maps[i])
        action = postprocessor(action)
        action = env_postprocessor({ACTION: action})[ACTION]
        action_np = action.to("cpu").numpy() if isinstance(action, torch.Tensor) else np.asarray(action)
        if action_np.ndim != 2 or action_np.shape[0] != n:
            raise RuntimeError(f"select_action must return (batch={n}, action_dim), got {action_np.shape}")

        for i, env in enumerate(envs):
            if done[i]:
                tip[i, t], distance[i, t], in_view[i, t] = last_row[i]
                continue
            obs, _, terminated, truncated, info = env.step(action_np[i])
            observations[i] = obs
            tip[i, t] = np.asarray(obs["agent_pos"][:3], dtype=float)
            distance[i, t] = float(info["distance_mm"])
            in_view[i, t] = bool(info.get("tool_in_view", True))
            success_any[i] |= bool(info.get("is_success", distance[i, t] <= trial_stats.SUCCESS_RADIUS_MM))
            env_min[i] = info.get("min_distance_mm")
            env_steps_to_min[i] = info.get("steps_to_min_distance")
            last_row[i] = (tip[i, t].copy(), distance[i, t], in_view[i, t])
            done[i] = bool(terminated or truncated)

    trials, saved = [], {}
    for i, spec in enumerate(specs):
        sphere_xy = image_fraction(envs[i], initial[i]["sphere_m"][None])[0]
        tip_xy = image_fraction(envs[i], tip[i])
        curve = np.concatenate([[initial[i]["distance_mm"]], distance[i]])
        metrics = trial_stats.trial_metrics(curve)
        if env_min[i] is not None and abs(float(env_min[i]) - metrics["min_distance_mm"]) > 1e-3:
            logging.warning(
                "trial %s/%d: env min_distance_mm %.3f differs from the curve's %.3f",
                spec.area,
                spec.trial_index,
                float(env_min[i]),
                metrics["min_distance_mm"],
            )
        points_i = (
            np.stack([p[i] for p in points_per_step]) if all(p is not None for p in points_per_step) else None
        )
        trials.append(
            {
                "area": spec.area,
                "trial_index": spec.trial_index,
                "seed": spec.seed,
                "min_distance_mm": round(metrics["min_distance_mm"], 4),
                "steps_to_min": metrics["steps_to_min"],
                "success": bool(success_any[i]),
                "env_min_distance_mm": None if env_min[i] is None else round(float(env_min[i]), 4),
                "env_steps_to_min_distance": None
                if env_steps_to_min[i] is None
                else int(env_steps_to_min[i]),
                "sphere_position_m": np.round(initial[i]["sphere_m"], 6).tolist(),
                "initial_tool_tip_m": np.round(initial[i]["tool_tip_m"], 6).tolist(),
                "initial_distance_mm": round(initial[i]["distance_mm"], 4),
                "tool_tip_m": np.round(tip[i], 6).tolist(),
                "distance_mm": np.round(distance[i], 4).tolist(),
                "tool_in_view": in_view[i].tolist(),
                "sphere_image_xy": np.round(sphere_xy, 5).tolist(),
                "tool_tip_image_xy": np.round(tip_xy, 5).tolist(),
                "attention_points": None if points_i is None else np.round(points_i, 5).tolist(),
            }
        )
        if keep_frames[i]:
            arrays = {
                "frames": np.stack(frames[i]).astype(np.uint8),
                "distance_mm": curve.astype(np.float32),
                "tool_tip_m": np.concatenate([initial[i]["tool_tip_m"][None], tip[i]]).astype(np.float32),
                "sphere_position_m": initial[i]["sphere_m"].astype(np.float32),
                "tool_in_view": in_view[i],
                "seed": np.int64(spec.seed),
                "area": np.str_(spec.area),
            }
            if points_i is not None:
                arrays["attention_points"] = points_i.astype(np.float32)
            if maps_per_step[i]:
                arrays["attention_maps"] = np.stack(maps_per_step[i]).astype(np.float16)
            saved[i] = arrays
    return trials, saved


def build_table(
    model: str,
    checkpoint: str,
    distractors: str,
    trials: list[dict],
    hide_tool_from_step: int | None = None,
    hide_tool_until_step: int | None = None,
) -> dict[str, Any]:
    """The `table1.json` dict: per-area and overall summaries plus the trial records."""
    per_area, overall = trial_stats.summarize_by_area(trials)
    return {
        "model": model,
        "checkpoint": checkpoint,
        "distractors": distractors,
        "hide_tool_from_step": hide_tool_from_step,
        "hide_tool_until_step": hide_tool_until_step,
        "areas": per_area,
        "overall": overall,
        "attention": trial_stats.attention_spread(trials),
        "attention_follows": trial_stats.attention_follows(trials),
        "trials": trials,
    }


def evaluate_policy(
    policy: Any,
    output_dir: str | Path,
    *,
    model: str,
    checkpoint: str,
    distractors: str = "paper",
    steps: int = 100,
    trials_per_area: int = 3,
    seed: int = 0,
    batch_size: int = 5,
    save_frames: bool = False,
    preprocessor: Callable = _identity,
    postprocessor: Callable = _identity,
    env_shape: dict[str, int] | None = None,
    fps: float = 18.0,
    device: str = "cpu",
    use_amp: bool = False,
    progress: bool = True,
    torch_threads: int = 1,
    policy_overrides: dict[str, Any] | None = None,
    hide_tool_from_step: int | None = None,
    hide_tool_until_step: int | None = None,
) -> dict[str, Any]:
    """Evaluate a loaded policy on all areas and write table1.json/.md, run_info.json (and frames/).

    Works with any object that has `reset()`, `select_action(batch)` and optionally `last_attention`.
    `policy_overrides` (the config fields the policy was loaded with in place of the checkpoint's) goes into
    run_info.json. Returns the table dict.
    """
    from gym_forceps.hashes import simulation_hashes

    from lerobot_tairnn.env_config import ForcepsEnvConfig

    env_shape = env_shape or {"height": 64, "width": 64, "action_dim": 7}
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    specs = trial_specs(trials_per_area, seed)
    batch_size = max(1, min(batch_size, len(specs)))
    env_preprocessor, env_postprocessor = ForcepsEnvConfig(
        observation_height=env_shape["height"],
        observation_width=env_shape["width"],
        distractors=distractors,
        action_dim=env_shape["action_dim"],
    ).get_env_processors()

    previous_threads = torch.get_num_threads()
    if torch_threads > 0:
        torch.set_num_threads(torch_threads)
    start = time.perf_counter()
    envs = make_envs(
        batch_size,
        distractors,
        steps,
        fps=fps,
        hide_tool_from_step=hide_tool_from_step,
        hide_tool_until_step=hide_tool_until_step,
        **env_shape,
    )
    frames_wanted = {area: save_frames for area in AREAS}
    trials: list[dict] = []
    try:
        with tqdm(
            total=len(specs), desc=f"eval {model} ({distractors})", unit="trial", disable=not progress
        ) as bar:
            for b in range(0, len(specs), batch_size):
                chunk = specs[b : b + batch_size]
                keep = []
                for spec in chunk:
                    keep.append(frames_wanted[spec.area])
                    frames_wanted[spec.area] = False
                chunk_trials, saved = run_batch(
                    policy,
                    envs,
                    chunk,
                    steps,
                    preprocessor,
                    postprocessor,
                    env_preprocessor,
                    env_postprocessor,
                    keep,
                    use_amp=use_amp,
                    device=device,
                )
                trials.extend(chunk_trials)
                for i, arrays in saved.items():
                    (output_dir / "frames").mkdir(exist_ok=True)
                    np.savez_compressed(output_dir / "frames" / f"{chunk[i].area}.npz", **arrays)
                bar.update(len(chunk))
                bar.set_postfix(success=f"{np.mean([t['success'] for t in trials]):.0%}")
    finally:
        for env in envs:
            env.close()
        torch.set_num_threads(previous_threads)
    wall_s = time.perf_counter() - start

    trials.sort(key=lambda t: (AREAS.index(t["area"]), t["trial_index"]))
    table = build_table(model, checkpoint, distractors, trials, hide_tool_from_step, hide_tool_until_step)
    write_outputs(table, output_dir)
    run_info = {
        "model": model,
        "checkpoint": checkpoint,
        "distractors": distractors,
        "hide_tool_from_step": hide_tool_from_step,
        "hide_tool_until_step": hide_tool_until_step,
        "steps": steps,
        "trials_per_area": trials_per_area,
        "seed": seed,
        "batch_size": batch_size,
        "device": device,
        "use_amp": use_amp,
        "policy_overrides": dict(policy_overrides or {}),
        **simulation_hashes(),
        "wall_s": round(wall_s, 3),
        "trials_per_s": round(len(specs) / wall_s, 4),
        "machine": f"{platform.platform()}, {platform.machine()}, {os.cpu_count()} CPUs",
    }
    (output_dir / "run_info.json").write_text(json.dumps(run_info, indent=2))
    return table


def write_outputs(table: dict[str, Any], output_dir: str | Path) -> None:
    """Write `table1.json` and `table1.md` for a table dict from `build_table`."""
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    (output_dir / "table1.json").write_text(json.dumps(table))
    (output_dir / "table1.md").write_text(trial_stats.table1_markdown(table))


def evaluate_checkpoint(cfg: ForcepsEvalConfig, progress: bool = True) -> dict[str, Any]:
    """Load `cfg.policy.path`, check it fits the env and evaluate it (library entry of the CLI)."""
    if cfg.output_dir is None:
        raise ConfigError(
            "--output_dir is required: the folder for table1.json, e.g. --output_dir=outputs/eval"
        )
    if cfg.env.distractors not in DISTRACTOR_LEVELS:
        raise ConfigError(
            f"--env.distractors must be one of {DISTRACTOR_LEVELS}, got {cfg.env.distractors!r}"
        )
    check_hide_tool_from_step(cfg.env.hide_tool_from_step)
    check_hide_tool_until_step(cfg.env.hide_tool_from_step, cfg.env.hide_tool_until_step)
    checkpoint = resolve_checkpoint(cfg.policy.path)
    overrides = {} if cfg.policy.query_position is None else {"query_position": cfg.policy.query_position}
    policy, preprocessor, postprocessor, policy_cfg = load_policy(checkpoint, cfg.policy.device, overrides)
    env_shape = env_shape_from_config(policy_cfg)
    check_features(policy_cfg, env_policy_features(**env_shape))
    use_amp = policy_cfg.use_amp if cfg.policy.use_amp is None else cfg.policy.use_amp
    return evaluate_policy(
        policy,
        cfg.output_dir,
        model=policy_cfg.type,
        checkpoint=checkpoint,
        distractors=cfg.env.distractors,
        steps=cfg.env.steps,
        trials_per_area=cfg.eval.trials_per_area,
        seed=cfg.seed,
        batch_size=cfg.eval.batch_size,
        save_frames=cfg.save_frames,
        preprocessor=preprocessor,
        postprocessor=postprocessor,
        env_shape=env_shape,
        fps=cfg.env.fps,
        device=cfg.policy.device,
        use_amp=bool(use_amp),
        progress=progress,
        torch_threads=cfg.eval.torch_threads,
        policy_overrides=overrides,
        hide_tool_from_step=cfg.env.hide_tool_from_step,
        hide_tool_until_step=cfg.env.hide_tool_until_step,
    )


def main(argv: Sequence[str] | None = None) -> None:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s", force=True)
    cfg = parse_config(ForcepsEvalConfig, argv, "lerobot-tairnn-eval")
    logging.info("eval config: %s", json.dumps(asdict(cfg), default=str))
    try:
        table = evaluate_checkpoint(cfg)
    except (CheckpointError, ConfigError) as e:
        raise SystemExit(f"lerobot-tairnn-eval: {e}") from None
    print(trial_stats.table1_markdown(table))
    print(f"wrote {Path(cfg.output_dir) / 'table1.json'}")


if __name__ == "__main__":
    main()
