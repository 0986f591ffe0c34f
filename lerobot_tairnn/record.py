"""`lerobot-tairnn-record`: record scripted-expert demonstrations of the forceps task as a LeRobotDataset.

    lerobot-tairnn-record --dataset.repo_id=local/forceps_pick_place --dataset.num_episodes=15 --seed=0
    lerobot-tairnn-record --dataset.root=DIR --dataset.num_episodes=30 --resume=true   # append to DIR

Each frame holds the endoscope image (`observation.image`), the tool-tip pose (`observation.state`,
[x, y, z, qw, qx, qy, qz], m, robot base frame) and the commanded next pose (`action`, same layout: the
first 7 values of the expert's 8-D action; the gripper opening is not recorded). Only successful episodes
are kept; episode `i`, attempt `k` uses the env seed `episode_seed(seed, i, k)`, so the same `--seed` gives
identical states and actions, and `--resume` continues the same sequence. The camera pose, intrinsics,
image size and env settings go to `meta/camera_info.json` (see `lerobot_tairnn.camera_info`).

Crash safety: the dataset is finalized after every episode (LeRobot keeps its data and episode parquet
files open until `finalize()`, and a killed process leaves them without a footer, unreadable), then
reopened with `LeRobotDataset.resume()`. Ctrl-C / SIGTERM / SIGKILL therefore lose at most the episode in
progress. A hard kill in the short `save_episode()` window can leave `meta/info.json` one episode ahead
and an unreadable last file; `--resume=true` repairs that (`repair_dataset`) before appending.
Checkpointing costs one data parquet, one episodes parquet (and one mp4) per episode, and 0.07-0.4 s
(typically 0.15 s) of finalize + resume per episode, against ~1.1 s of simulation per episode; 15 episodes
record in 17-23 s with video (22 s with PNG) on 2 shared CPU cores, plus ~8 s of imports.

Image storage, measured with benchmarks/bench_image_storage.py (3 episodes, 64x64, 2 shared CPU cores,
PyAV decoding, num_workers=0, random windows; measured before the Makefile installed FFmpeg for torchcodec):

    storage         size     150-offset windows           16-offset windows
    PNG in parquet  1.58 MB  10.2 samples/s (1525 fr/s)   55.7 samples/s ( 892 fr/s)
    AV1 video       0.32 MB  40.7 samples/s (6102 fr/s)  161.3 samples/s (2581 fr/s)

Video loads the long recurrent-policy windows 4x faster (short ones 2.9x) and is 5x smaller, at a mean
absolute pixel error of 0.016 (in [0, 1]) from AV1 compression, so `--dataset.use_videos` defaults to true.
"""

import contextlib
import logging
import shutil
import signal
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
from gym_forceps.expert import APPROACH_STEPS, ScriptedExpert, validate_approach_steps
from gym_forceps.tasks import TASK_DESCRIPTIONS
from tqdm import tqdm

from lerobot_tairnn.camera_info import read_camera_info, write_camera_info
from lerobot_tairnn.cli import parse_config
from lerobot_tairnn.env_config import check_hide_tool_from_step, check_hide_tool_until_step

logger = logging.getLogger(__name__)

ROBOT_TYPE = "forceps_sim"
TASK_DESCRIPTION = TASK_DESCRIPTIONS["pick_place"]
POSE_NAMES = ["x", "y", "z", "qw", "qx", "qy", "qz"]
POSE_DIM = len(POSE_NAMES)
# Copy of meta/info.json as of the last complete episode: LeRobot writes info.json in place (not atomically),
# so a kill at the wrong moment truncates it. Removed once the recording completes.
CHECKPOINT_DIR = ".recorder_checkpoint"
DISTRACTOR_LEVELS = ("none", "paper", "strong")
INITIAL_AREA_MODES = ("random", "cycle")
# The expert's phases after the approach take up to 119 control steps, and ForcepsPickPlace-v0 ends an episode
# at 250 (its registration in gym_forceps/__init__.py).
MAX_APPROACH_STEPS = 130
# Values of env settings added after the first release, for datasets whose camera_info.json predates them.
LEGACY_ENV_SETTINGS = {
    "initial_areas": "random",
    "approach_variation": 1.0,
    "approach_steps": [28, 37],
    "hide_tool_from_step": None,
    "hide_tool_until_step": None,
}


@dataclass
class DatasetRecordConfig:
    """Where and how the demonstrations are stored.

    Args:
        repo_id: dataset id, `{hf_user}/{name}`; only used on the Hub when `push_to_hub` is true.
        root: local directory of the dataset; None means LeRobot's default, `$HF_LEROBOT_HOME/{repo_id}`.
        num_episodes: number of successful episodes the dataset should hold (the paper records 15).
        push_to_hub: upload the finished dataset with `LeRobotDataset.push_to_hub()`.
        private: create the Hub repository as private.
        use_videos: store images as AV1 video (true) or as PNG inside the parquet files (false). Video
            loads training windows 3-4x faster here and is 5x smaller (see the module docstring).
        task: the natural-language task string stored with every frame.
        image_writer_threads: threads writing PNG frames during recording (0 writes them inline).
        max_attempts_per_episode: consecutive failed expert runs tolerated before giving up.
    """

    repo_id: str = "local/forceps_pick_place"
    root: str | None = None
    num_episodes: int = 15
    push_to_hub: bool = False
    private: bool = False
    use_videos: bool = True
    task: str = TASK_DESCRIPTION
    image_writer_threads: int = 0
    max_attempts_per_episode: int = 10


@dataclass
class RecordEnvConfig:
    """The gym_forceps scene the expert acts in.

    Args:
        task: gym id inside the `gym_forceps` namespace.
        distractors: visual disturbances: "none", "paper" (as in the paper) or "strong".
        fps: control rate in Hz, also the dataset's fps.
        observation_height: endoscope image height in pixels.
        observation_width: endoscope image width in pixels.
        initial_areas: where each episode's sphere starts. "random": the env draws one of the five
            areas I-V from the episode's seed, so 15 episodes may cover an area once or not at all.
            "cycle": episode i starts in area I-V in turn (i mod 5), so every 5 episodes cover each
            area once and 15 give the 3 per area of the paper's evaluation protocol.
        hide_tool_from_step: from this control step of each episode on (0: from its first frame) the frames
            leave the tool and its shadow out, as when it leaves the endoscope's view, while the states and
            actions are the expert's as ever: demonstrations in which only the robot's own position says
            where the tool is. None (the default) always shows it.
        hide_tool_until_step: with hide_tool_from_step, the step of each episode from which the frames show
            the tool again, so it is hidden over the steps in between only; None (the default) hides it to
            the episode's end.
    """

    task: str = "ForcepsPickPlace-v0"
    distractors: str = "paper"
    fps: int = 18
    observation_height: int = 64
    observation_width: int = 64
    initial_areas: str = "random"
    hide_tool_from_step: int | None = None
    hide_tool_until_step: int | None = None


@dataclass
class ExpertConfig:
    """The scripted demonstrator.

    Args:
        right_side_bias: approach from the right side (the paper's biased-data ablation).
        approach_variation: how much the approach path varies between episodes, in [0, 1]: 1 draws its
            duration, sideways swing and curvature over their whole ranges (the default dataset); 0 gives
            every episode the same path shape from its start pose to the sphere. The spheres, start poses and
            the later phases do not change with it.
        approach_steps: the range [low, high] of the approach's duration in control steps, drawn per
            episode (the default, 28-37, is 1.6-2.1 s at 18 Hz). The grasp begins when the tool arrives, so
            in a narrow range arriving and having moved for about 30 steps coincide in every episode; a wide
            one, e.g. [20, 60], leaves arrival as the only cue for when the approach ends. The later
            phases take up to 119 steps and an episode must end within the task's 250, so high <= 130.
    """

    right_side_bias: bool = False
    approach_variation: float = 1.0
    approach_steps: tuple[int, int] = APPROACH_STEPS


@dataclass
class RecordConfig:
    """Record scripted-expert demonstrations into a LeRobot v3.0 dataset.

    Args:
        seed: base seed; episode i, attempt k uses `episode_seed(seed, i, k)`.
        resume: append missing episodes to an existing dataset at `--dataset.root` (repairing it first
            if a previous run was killed) instead of creating a new one.
    """

    dataset: DatasetRecordConfig = field(default_factory=DatasetRecordConfig)
    env: RecordEnvConfig = field(default_factory=RecordEnvConfig)
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    seed: int = 0
    resume: bool = False

    def __post_init__(self):
        if self.env.distractors not in DISTRACTOR_LEVELS:
            raise ValueError(
                f"--env.distractors must be one of {DISTRACTOR_LEVELS}, got {self.env.distractors!r}"
            )
        if not 0.0 <= self.expert.approach_variation <= 1.0:
            raise ValueError(
                f"--expert.approach_variation must be in [0, 1] (1: the default recording), got "
                f"{self.expert.approach_variation}"
            )
        try:
            self.expert.approach_steps = validate_approach_steps(self.expert.approach_steps)
        except ValueError as err:
            raise ValueError(f"--expert.{err}, e.g. --expert.approach_steps='[20, 60]'") from None
        if self.expert.approach_steps[1] > MAX_APPROACH_STEPS:
            raise ValueError(
                f"--expert.approach_steps={list(self.expert.approach_steps)} would run the episode past the "
                f"task's 250 steps; keep high at {MAX_APPROACH_STEPS} or below"
            )
        if self.env.initial_areas not in INITIAL_AREA_MODES:
            raise ValueError(
                f"--env.initial_areas must be one of {INITIAL_AREA_MODES}, got {self.env.initial_areas!r}"
            )
        check_hide_tool_from_step(self.env.hide_tool_from_step)
        check_hide_tool_until_step(self.env.hide_tool_from_step, self.env.hide_tool_until_step)
        if self.dataset.num_episodes < 1:
            raise ValueError(f"--dataset.num_episodes must be >= 1, got {self.dataset.num_episodes}")
        if self.env.fps <= 0:
            raise ValueError(f"--env.fps must be positive, got {self.env.fps}")


class RecordError(RuntimeError):
    """A problem with the requested recording the user must fix (bad root, incompatible dataset...)."""


# ── Dataset layout ────────────────────────────────────────────────────────────────────────────────────


def build_features(height: int, width: int, use_videos: bool) -> dict[str, dict]:
    """LeRobot feature spec of the forceps demonstrations."""
    return {
        "observation.image": {
            "dtype": "video" if use_videos else "image",
            "shape": (height, width, 3),
            "names": ["height", "width", "channels"],
        },
        "observation.state": {"dtype": "float32", "shape": (POSE_DIM,), "names": list(POSE_NAMES)},
        "action": {"dtype": "float32", "shape": (POSE_DIM,), "names": list(POSE_NAMES)},
    }


def episode_seed(base_seed: int, episode_index: int, attempt: int) -> int:
    """Env seed of episode `episode_index`, try `attempt`: a pure function of its arguments."""
    return int(np.random.SeedSequence([base_seed, episode_index, attempt]).generate_state(1)[0] & 0x7FFFFFFF)


def resolve_root(cfg: DatasetRecordConfig) -> Path:
    from lerobot.utils.constants import HF_LEROBOT_HOME

    return Path(cfg.root).expanduser() if cfg.root else HF_LEROBOT_HOME / cfg.repo_id


def env_settings(cfg: RecordConfig) -> dict:
    """The env settings stored in (and checked against) `meta/camera_info.json`."""
    return {
        "task": cfg.env.task,
        "distractors": cfg.env.distractors,
        "fps": cfg.env.fps,
        "observation_height": cfg.env.observation_height,
        "observation_width": cfg.env.observation_width,
        "right_side_bias": cfg.expert.right_side_bias,
        "approach_variation": cfg.expert.approach_variation,
        "approach_steps": list(cfg.expert.approach_steps),
        "initial_areas": cfg.env.initial_areas,
        "hide_tool_from_step": cfg.env.hide_tool_from_step,
        "hide_tool_until_step": cfg.env.hide_tool_until_step,
    }


def stored_env_setting(camera_info: dict | None, key: str):
    """The env setting `key` a recording's `camera_info.json` holds (for a setting added after the recording
    was made, the value recordings had before it)."""
    return (camera_info or {}).get("env", {}).get(key, LEGACY_ENV_SETTINGS.get(key))


def recorded_env_setting(root: Path, key: str):
    """The env setting `key` the dataset at `root` was recorded with (`stored_env_setting`)."""
    return stored_env_setting(read_camera_info(root), key)


def recorded_seed(root: Path) -> int | None:
    """The `--seed` the dataset at `root` was recorded with (None for a dataset that does not say)."""
    seed = ((read_camera_info(root) or {}).get("recording") or {}).get("seed")
    return None if seed is None else int(seed)


# What of this module decides a recording's content (which seeds and areas, the env, the frames kept); the
# rest (resume, repair, progress, errors) does not, and editing it should not force re-recordings.
RECORDER_DATA_FUNCTIONS = (
    "build_features",
    "episode_seed",
    "episode_area",
    "make_env",
    "run_expert_episode",
    "_successful_episode",
)
# Recorder hashes of earlier versions whose default recordings are the installed one's (see
# gym_forceps.hashes.EQUIVALENT_HASHES). Old hash -> what changed.
EQUIVALENT_RECORDER_SHA256 = {
    "45b680567ceb976cebb33d689ea9e4ccffa6c1a9eb98e72947cd1663399aa1ce": (
        "2026-12-20, --expert.approach_variation (default 1: the draws of the expert before it)"
    ),
    "f804b2ba5a1d2fb6fb4735e6837cef0fea5c3e63c6e36d5b8ff41f2bac41efba": (
        "2026-12-21, --expert.approach_steps (default 28-37 steps, the range the expert drew from before)"
    ),
    "c25d12f641e518818896955c11c34d41468ebbc7179f9afebe0bea921cdd09e6": (
        "2026-12-23, --env.hide_tool_from_step (default unset: the tool is always drawn, as before)"
    ),
    "5d0f2d946441d33efd255cab67504d7741b44f687578ade4d9ef11afb9b2e4a5": (
        "2026-12-25, --env.hide_tool_until_step (default unset: a hidden tool stays hidden, as before)"
    ),
}
RECORDER_PART = f"the recorder (lerobot_tairnn/record.py: {', '.join(RECORDER_DATA_FUNCTIONS)})"


def recorder_sha256() -> str:
    """SHA-256 of the syntax trees of RECORDER_DATA_FUNCTIONS (without docstrings, comments and layout), as
    `gym_forceps.hashes` takes the simulation's."""
    import ast
    import hashlib
    import inspect
    import textwrap

    from gym_forceps.hashes import without_docstrings

    digest = hashlib.sha256()
    for name in RECORDER_DATA_FUNCTIONS:
        tree = ast.parse(textwrap.dedent(inspect.getsource(globals()[name])))
        digest.update(f"{name}\0{ast.dump(without_docstrings(tree))}\0".encode())
    return digest.hexdigest()


def simulation_mismatch(root: Path) -> str | None:
    """Why the dataset at `root` does not come from the installed simulation (its scene, constants or code)
    and recorder, or None when it does.

    A dataset recorded before a hash was stored cannot be checked against it: that is logged, not refused.
    """
    from gym_forceps.hashes import HASHED_PARTS, compare_hashes

    camera_info = read_camera_info(root) or {}
    differing, absent = compare_hashes(camera_info.get("env", {}))
    absent_parts = [HASHED_PARTS[key] for key in absent]
    stored = camera_info.get("recording", {}).get("recorder_sha256")
    installed = recorder_sha256()
    if stored is None:
        absent_parts.append(RECORDER_PART)
    elif stored != installed and stored not in EQUIVALENT_RECORDER_SHA256:
        differing.append(f"{RECORDER_PART} (recorder_sha256 {stored[:12]}..., installed {installed[:12]}...)")
    if absent_parts:
        logger.warning(
            "%s does not record which version of %s it was recorded with (it predates those hashes); if "
            "they changed since, record it again.",
            root,
            " or ".join(absent_parts),
        )
    if differing:
        return (
            f"it was recorded on another version of {'; and of '.join(differing)}, so it differs from the "
            "simulation the policies are evaluated in"
        )
    return None


def episode_area(mode: str, episode_index: int) -> str | None:
    """Initial area of episode `episode_index`, or None to let the env draw it from the seed."""
    from gym_forceps.constants import AREA_NAMES

    return AREA_NAMES[episode_index % len(AREA_NAMES)] if mode == "cycle" else None


# ── Expert rollouts ───────────────────────────────────────────────────────────────────────────────────


def make_env(cfg: RecordEnvConfig):
    import gym_forceps  # noqa: F401  (registers the gym ids)
    import gymnasium as gym

    return gym.make(
        f"gym_forceps/{cfg.task}",
        obs_height=cfg.observation_height,
        obs_width=cfg.observation_width,
        fps=float(cfg.fps),
        distractors=cfg.distractors,
        action_dim=8,
        hide_tool_from_step=cfg.hide_tool_from_step,
        hide_tool_until_step=cfg.hide_tool_until_step,
    )


def run_expert_episode(
    env,
    seed: int,
    right_side_bias: bool = False,
    on_step=None,
    initial_area: str | None = None,
    approach_variation: float = 1.0,
    approach_steps: tuple[int, int] = APPROACH_STEPS,
) -> tuple[list[dict], bool]:
    """Roll out the scripted expert once; returns (frames, success).

    A frame is {"observation.image", "observation.state", "action"}: the observation the expert saw and
    the 7-D pose it commanded next. `initial_area` None lets the env draw the area from `seed`.
    """
    expert = ScriptedExpert(
        env.unwrapped,
        seed=seed,
        right_side_bias=right_side_bias,
        approach_variation=approach_variation,
        approach_steps=approach_steps,
    )
    options = None if initial_area is None else {"initial_area": initial_area}
    obs, info = env.reset(seed=seed, options=options)
    expert.reset()
    frames = []
    terminated = truncated = False
    while not (expert.done or terminated or truncated):
        action = np.asarray(expert.act(obs), dtype=np.float32)
        frames.append(
            {
                "observation.image": np.asarray(obs["pixels"], dtype=np.uint8),
                "observation.state": np.asarray(obs["agent_pos"], dtype=np.float32),
                "action": action[:POSE_DIM].copy(),
            }
        )
        obs, _, terminated, truncated, info = env.step(action)
        if on_step is not None:
            on_step(len(frames))
    return frames, bool(info.get("is_success", False))


# ── Opening, checking and repairing the dataset root ─────────────────────────────────────────────────


def is_dataset_root(root: Path) -> bool:
    return (root / "meta" / "info.json").is_file()


def check_root_for_create(root: Path) -> None:
    """Refuse to create a dataset over anything that exists (an empty directory is fine)."""
    if not root.exists():
        return
    if is_dataset_root(root):
        raise RecordError(
            f"{root} already holds a LeRobot dataset; refusing to overwrite it. Pass --resume=true to append "
            "episodes to it, or choose another --dataset.root / --dataset.repo_id."
        )
    if not root.is_dir() or any(root.iterdir()):
        raise RecordError(
            f"{root} exists but is not a LeRobot dataset (no meta/info.json); choose another --dataset.root."
        )
    root.rmdir()  # empty: LeRobotDataset.create() insists on making it itself


def check_root_for_resume(root: Path) -> None:
    if not root.exists():
        raise RecordError(
            f"--resume=true but there is no dataset at {root}. Drop --resume (or pass --resume=false) to "
            "create a new dataset there, or point --dataset.root at the dataset to append to."
        )
    if not is_dataset_root(root):
        raise RecordError(f"--resume=true but {root} is not a LeRobot dataset (no meta/info.json).")


def _readable_parquet(path: Path) -> bool:
    import pyarrow.parquet as pq

    try:
        pq.read_metadata(path)
        return True
    except Exception:
        return False


def repair_dataset(root: Path) -> list[str]:
    """Bring a dataset left by a killed recorder back to its last complete episode.

    Because the recorder finalizes after every episode, only the episode being saved can be incomplete:
    its parquet files may lack a footer, its video or staging images may be half written, and
    `meta/info.json` / `meta/stats.json` may already count it. This deletes the unreadable or unreferenced
    files and recomputes the totals and stats from the complete episodes. Returns what it did.
    """
    import pyarrow.parquet as pq
    from lerobot.datasets.compute_stats import aggregate_stats
    from lerobot.datasets.io_utils import load_info, write_info, write_stats
    from lerobot.datasets.utils import DEFAULT_EPISODES_PATH
    from lerobot.utils.utils import unflatten_dict

    actions = []
    info_path = root / "meta" / "info.json"
    backup = root / CHECKPOINT_DIR / "info.json"
    try:
        load_info(root)
    except (ValueError, TypeError, KeyError):  # json.JSONDecodeError is a ValueError
        if not backup.is_file():
            raise RecordError(
                f"{info_path} is corrupt and there is no checkpoint copy to restore it from."
            ) from None
        shutil.copyfile(backup, info_path)
        actions.append(f"restored meta/info.json from {CHECKPOINT_DIR}/info.json")
    remove_empty_staging(root)
    for tmp in [root / "images", *root.glob("tmp*")]:
        if tmp.is_dir():
            shutil.rmtree(tmp)
            actions.append(f"removed staging directory {tmp.relative_to(root)}")
    stale_camera_tmp = root / "meta" / "camera_info.json.tmp"
    if stale_camera_tmp.exists():
        stale_camera_tmp.unlink()

    # Complete episodes: rows of readable episode-metadata files whose data (and video) files are readable.
    episode_rows = []
    for path in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
        if not _readable_parquet(path):
            path.unlink()
            actions.append(f"removed incomplete {path.relative_to(root)}")
            continue
        episode_rows.extend(pq.read_table(path).to_pylist())
    episode_rows.sort(key=lambda row: row["episode_index"])
    info = load_info(root)
    video_keys = [key for key, ft in info.features.items() if ft["dtype"] == "video"]

    referenced = set()
    complete = []
    for expected_index, row in enumerate(episode_rows):
        files = [
            root
            / info.data_path.format(chunk_index=row["data/chunk_index"], file_index=row["data/file_index"])
        ]
        files += [
            root
            / info.video_path.format(
                video_key=key,
                chunk_index=row[f"videos/{key}/chunk_index"],
                file_index=row[f"videos/{key}/file_index"],
            )
            for key in video_keys
        ]
        if row["episode_index"] != expected_index or not all(f.is_file() for f in files):
            break
        if not _readable_parquet(files[0]):
            break
        complete.append(row)
        referenced.update(files)
    for row in episode_rows[len(complete) :]:
        path = root / DEFAULT_EPISODES_PATH.format(
            chunk_index=row["meta/episodes/chunk_index"], file_index=row["meta/episodes/file_index"]
        )
        if path.exists():
            path.unlink()
            actions.append(f"removed metadata of incomplete episode {row['episode_index']}")
    for sub in ("data", "videos"):
        for path in sorted((root / sub).rglob("*")):
            if path.is_file() and path not in referenced:
                path.unlink()
                actions.append(f"removed unreferenced {path.relative_to(root)}")

    total_frames = sum(row["length"] for row in complete)
    counts_differ = info.total_episodes != len(complete) or info.total_frames != total_frames
    if counts_differ:
        actions.append(
            f"meta/info.json: {info.total_episodes} -> {len(complete)} episodes, "
            f"{info.total_frames} -> {total_frames} frames"
        )
    if counts_differ or actions:
        info.total_episodes = len(complete)
        info.total_frames = total_frames
        info.splits = {"train": f"0:{len(complete)}"} if complete else {}
        write_info(info, root)
        if complete:
            episode_stats = [
                unflatten_dict(
                    {
                        k.removeprefix("stats/"): np.asarray(v)
                        for k, v in row.items()
                        if k.startswith("stats/")
                    }
                )
                for row in complete
            ]
            write_stats(aggregate_stats(episode_stats), root)
        else:  # nothing complete: back to an empty dataset LeRobotDataset.resume() can append to
            info.total_tasks = 0
            write_info(info, root)
            for path in (root / "meta" / "stats.json", root / "meta" / "tasks.parquet"):
                path.unlink(missing_ok=True)
            shutil.rmtree(root / "meta" / "episodes", ignore_errors=True)
    return actions


def remove_empty_staging(root: Path) -> None:
    """LeRobot deletes each episode's staging PNGs under `images/` but leaves the empty folders."""
    staging = root / "images"
    if staging.is_dir() and not any(p.is_file() for p in staging.rglob("*")):
        shutil.rmtree(staging)


def save_checkpoint(root: Path) -> None:
    """Keep a copy of meta/info.json as of now (all episodes complete) for `repair_dataset`."""
    checkpoint = root / CHECKPOINT_DIR
    checkpoint.mkdir(exist_ok=True)
    tmp = checkpoint / "info.json.tmp"
    shutil.copyfile(root / "meta" / "info.json", tmp)
    tmp.replace(checkpoint / "info.json")


def check_compatible(root: Path, cfg: RecordConfig) -> None:
    """Raise if the dataset at `root` was recorded with other features, fps, task or env settings."""
    from lerobot.datasets.io_utils import load_info, load_tasks

    info = load_info(root)
    problems = []
    if info.fps != cfg.env.fps:
        problems.append(f"fps {info.fps} != --env.fps={cfg.env.fps}")
    wanted = build_features(cfg.env.observation_height, cfg.env.observation_width, cfg.dataset.use_videos)
    for key, ft in wanted.items():
        have = info.features.get(key)
        if have is None:
            problems.append(f"feature {key!r} missing")
            continue
        for attr in ("dtype", "shape", "names"):
            if list(np.atleast_1d(have.get(attr))) != list(np.atleast_1d(ft[attr])):
                hint = " (pass the matching --dataset.use_videos)" if attr == "dtype" else ""
                problems.append(f"{key}.{attr} {have.get(attr)} != {ft[attr]}{hint}")
    if info.total_tasks > 0:
        tasks = list(load_tasks(root).index)
        if tasks != [cfg.dataset.task]:
            problems.append(f"task strings {tasks} != --dataset.task={cfg.dataset.task!r}")
    stored = read_camera_info(root)
    if stored is None:
        problems.append("no meta/camera_info.json (not recorded by lerobot-tairnn-record)")
    else:
        for key, value in env_settings(cfg).items():
            have = stored_env_setting(stored, key)
            if have != value:
                problems.append(f"env {key} {have!r} != {value!r}")
        mismatch = simulation_mismatch(root)
        if mismatch:
            problems.append(mismatch + "; record a new dataset at another --dataset.root")
        # Another base seed would draw the added episodes from another sequence than the saved ones.
        seed = recorded_seed(root)
        if seed is not None and seed != cfg.seed:
            problems.append(f"seed {seed} != --seed={cfg.seed} (pass --seed={seed} to complete it)")
    if problems:
        raise RecordError(
            f"--resume=true but the dataset at {root} was recorded differently: " + "; ".join(problems)
        )


# ── Recording ─────────────────────────────────────────────────────────────────────────────────────────


class InterruptGuard:
    """Turns SIGINT and SIGTERM into a KeyboardInterrupt raised where the recorder checks for it.

    The handler only marks the signal pending; `check()` raises it. The recorder checks at every env step
    (`StopOnSignal`) and on leaving `critical()`, so Ctrl-C or a job scheduler's SIGTERM never stops
    `save_episode()` / `finalize()` half way. Raising from the handler itself lands wherever the main
    thread is, and inside a finalizer (a replaced dataset's, say) Python prints "Exception ignored" and
    goes on: the recorder then recorded every episode left. A second signal outside `critical()` raises at
    once, for a recorder stuck where it never checks.
    """

    def __init__(self):
        self._in_critical = False
        self._pending: int | None = None
        self._previous = {}

    def _handler(self, signum, frame):
        already_pending = self._pending is not None
        self._pending = signum
        if already_pending:
            self.check()

    def check(self) -> None:
        """Raise the pending signal as KeyboardInterrupt, unless an episode is being written."""
        if self._pending is not None and not self._in_critical:
            raise KeyboardInterrupt(f"signal {self._pending}")

    def __enter__(self):
        with contextlib.suppress(ValueError):  # not the main thread: leave signals alone
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._previous[signum] = signal.signal(signum, self._handler)
        return self

    def __exit__(self, *exc):
        for signum, previous in self._previous.items():
            signal.signal(signum, previous)
        return False

    @contextlib.contextmanager
    def critical(self):
        self._in_critical = True
        try:
            yield
        finally:
            self._in_critical = False
        self.check()


class StopOnSignal(gym.Wrapper):
    """The env, with `guard.check()` before every step: where a signal stops the episode in progress."""

    def __init__(self, env: gym.Env, guard: InterruptGuard):
        super().__init__(env)
        self.guard = guard

    def step(self, action):
        self.guard.check()
        return self.env.step(action)


def record(cfg: RecordConfig) -> Path:
    """Record (or complete, with `cfg.resume`) the dataset; returns its root."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.utils.import_utils import get_safe_default_video_backend

    root = resolve_root(cfg.dataset)
    # Resolve the decoder once: LeRobot probes (and warns about) torchcodec on every create/resume.
    probe_logger = logging.getLogger("lerobot.utils.import_utils")  # its warning is a long traceback
    level, probe_logger.level = probe_logger.level, logging.ERROR
    try:
        video_backend = get_safe_default_video_backend()
    finally:
        probe_logger.setLevel(level)
    logger.info(f"Video decoding backend for reading the dataset back: {video_backend}")
    open_kwargs = {"image_writer_threads": cfg.dataset.image_writer_threads, "video_backend": video_backend}
    if cfg.resume:
        check_root_for_resume(root)
        for action in repair_dataset(root):
            logger.warning(f"repaired {root}: {action}")
        check_compatible(root, cfg)
        save_checkpoint(root)
        ds = LeRobotDataset.resume(cfg.dataset.repo_id, root=root, **open_kwargs)
        camera_info = read_camera_info(root)
        camera_info["recording"]["episodes"] = camera_info["recording"]["episodes"][: ds.meta.total_episodes]
    else:
        check_root_for_create(root)
        ds = None

    guard = InterruptGuard()
    env = StopOnSignal(make_env(cfg.env), guard)
    if ds is None:
        from gym_forceps.hashes import simulation_hashes

        camera_info = {
            "camera": env.unwrapped.camera_pose(),
            "env": {**env_settings(cfg), **simulation_hashes()},
            "recording": {
                "seed": cfg.seed,
                "robot_type": ROBOT_TYPE,
                "recorder_sha256": recorder_sha256(),
                "episodes": [],
            },
        }
        ds = LeRobotDataset.create(
            cfg.dataset.repo_id,
            fps=cfg.env.fps,
            features=build_features(
                cfg.env.observation_height, cfg.env.observation_width, cfg.dataset.use_videos
            ),
            root=root,
            robot_type=ROBOT_TYPE,
            use_videos=cfg.dataset.use_videos,
            **open_kwargs,
        )
        write_camera_info(root, camera_info)
        save_checkpoint(root)

    start = ds.meta.total_episodes
    skipped_total = []
    bar = tqdm(total=cfg.dataset.num_episodes, initial=min(start, cfg.dataset.num_episodes), unit="episode")
    bar.set_postfix(frames=ds.meta.total_frames)
    try:
        with guard:
            for episode_index in range(start, cfg.dataset.num_episodes):
                frames, seed, skipped = _successful_episode(
                    env, cfg, episode_index, bar, ds.meta.total_frames
                )
                area = env.unwrapped.initial_area
                skipped_total += skipped
                with guard.critical():
                    for frame in frames:
                        ds.add_frame({**frame, "task": cfg.dataset.task})
                    ds.save_episode()
                    # Checkpoint: close the parquet files so a kill cannot take this episode with it.
                    ds.finalize()
                    camera_info["recording"]["episodes"].append(
                        {
                            "episode_index": episode_index,
                            "seed": seed,
                            "initial_area": area,
                            "skipped_seeds": skipped,
                        }
                    )
                    write_camera_info(root, camera_info)
                    save_checkpoint(root)
                bar.update(1)
                bar.set_postfix(frames=ds.meta.total_frames, skipped=len(skipped_total))
                if episode_index + 1 < cfg.dataset.num_episodes:
                    ds = LeRobotDataset.resume(cfg.dataset.repo_id, root=root, **open_kwargs)
    except KeyboardInterrupt:
        logger.warning(
            f"Interrupted: the episode in progress is dropped; {ds.meta.total_episodes} episodes are saved "
            f"in {root}. Rerun with --resume=true to record the rest."
        )
        raise
    finally:
        bar.close()
        env.close()
        if ds.writer is not None and ds.has_pending_frames():
            ds.clear_episode_buffer()
        ds.finalize()
        remove_empty_staging(root)
    shutil.rmtree(root / CHECKPOINT_DIR, ignore_errors=True)  # complete: nothing left to repair
    if skipped_total:
        logger.warning(f"Skipped {len(skipped_total)} failed expert runs (seeds {skipped_total}).")

    if cfg.dataset.push_to_hub:
        LeRobotDataset(cfg.dataset.repo_id, root=root).push_to_hub(private=cfg.dataset.private)
    return root


def _successful_episode(env, cfg: RecordConfig, episode_index: int, bar, frames_before: int):
    skipped = []
    for attempt in range(cfg.dataset.max_attempts_per_episode):
        seed = episode_seed(cfg.seed, episode_index, attempt)

        def on_step(n, seed=seed):
            if n % 25 == 0:
                bar.set_postfix(frames=frames_before + n, seed=str(seed), skipped=len(skipped))

        frames, success = run_expert_episode(
            env,
            seed,
            cfg.expert.right_side_bias,
            on_step=on_step,
            initial_area=episode_area(cfg.env.initial_areas, episode_index),
            approach_variation=cfg.expert.approach_variation,
            approach_steps=cfg.expert.approach_steps,
        )
        if success:
            return frames, seed, skipped
        skipped.append(seed)
        tqdm.write(f"episode {episode_index}: expert failed with seed {seed}, retrying with the next seed")
    raise RecordError(
        f"The expert failed {cfg.dataset.max_attempts_per_episode} times in a row on episode {episode_index} "
        f"(seeds {skipped}); check the env settings or raise --dataset.max_attempts_per_episode."
    )


def describe_dataset(repo_id: str, root: Path) -> str:
    """A short report of what the dataset at `root` holds and how to open it."""
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata(repo_id, root=root)
    lines = [
        f"Dataset {repo_id} at {root}",
        f"  episodes: {meta.total_episodes}, frames: {meta.total_frames}, fps: {meta.fps}",
        "  features:",
    ]
    for key, ft in meta.features.items():
        lines.append(f"    {key}: {ft['dtype']} {tuple(ft['shape'])}")
    lines.append("  camera info: meta/camera_info.json (lerobot_tairnn.camera_info.camera_pose_from_dataset)")
    lines.append("Open it with:")
    lines.append("  from lerobot.datasets.lerobot_dataset import LeRobotDataset")
    lines.append(f'  ds = LeRobotDataset("{repo_id}", root="{root}")')
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Console entry point; `argv` defaults to the process's command line."""
    import lerobot_tairnn  # noqa: F401  (sets MUJOCO_GL before MuJoCo loads)

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    cfg = parse_config(RecordConfig, argv, "lerobot-tairnn-record")
    logger.info(f"Recording with {asdict(cfg)}")
    started = time.perf_counter()
    try:
        root = record(cfg)
    except RecordError as err:
        raise SystemExit(f"error: {err}") from None
    except KeyboardInterrupt:
        raise SystemExit(130) from None
    print(describe_dataset(cfg.dataset.repo_id, root))
    print(f"Recorded in {time.perf_counter() - started:.1f} s")


if __name__ == "__main__":
    main()
