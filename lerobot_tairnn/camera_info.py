"""The endoscope camera pose stored beside a recorded LeRobot dataset.

TAIRNN needs the camera's pose in the robot base frame to relate image keypoints to tool poses, so the
recorder writes it (with the intrinsics, the image size and the env settings) to `meta/camera_info.json`.

Why a file of our own: LeRobot 0.6.1 rewrites `meta/info.json` from its typed `DatasetInfo` on every
`save_episode()` and drops unknown keys (`DatasetInfo.from_dict`), so extra keys there would not survive a
`--resume`. A separate file under `meta/` is left alone by LeRobot's writes and is uploaded by
`LeRobotDataset.push_to_hub()` (which uploads the whole root except `images/`).

Layout of the file (JSON):
    {"camera": env.unwrapped.camera_pose(),  # base_from_camera (4x4), position, quaternion_wxyz, ...
     "env": {"task": ..., "distractors": ..., "fps": ..., "observation_height": ..., ...,
             "scene_sha256": ..., "constants_sha256": ..., "code_sha256": ...},  # gym_forceps.hashes;
                                                       # absent in datasets from before each
     "recording": {"seed": ..., "recorder_sha256": ...,  # lerobot_tairnn.record.recorder_sha256
                   "episodes": [{"episode_index": 0, "seed": ..., "skipped_seeds": []}]}}
"""

import json
import os
from pathlib import Path
from typing import Any

CAMERA_INFO_PATH = "meta/camera_info.json"


def write_camera_info(root: str | Path, info_dict: dict[str, Any]) -> Path:
    """Write `info_dict` to `<root>/meta/camera_info.json` atomically (a kill never leaves half a file).

    Returns the path written.
    """
    path = Path(root) / CAMERA_INFO_PATH
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp_path = path.with_suffix(".json.tmp")
    with open(tmp_path, "w") as f:
        json.dump(info_dict, f, indent=2)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp_path, path)
    return path


def read_camera_info(root: str | Path) -> dict[str, Any] | None:
    """Read `<root>/meta/camera_info.json`; None when the dataset has none (e.g. not recorded by us)."""
    path = Path(root) / CAMERA_INFO_PATH
    if not path.is_file():
        return None
    with open(path) as f:
        return json.load(f)


def camera_pose_from_dataset(ds_meta_or_root: Any) -> list[float] | None:
    """The camera pose `[x, y, z, qw, qx, qy, qz]` recorded with a dataset, or None if it has none.

    Position in metres and orientation of the OpenCV-convention camera axes (x right, y down, z forward),
    both in the robot base frame.

    Args:
        ds_meta_or_root: a `LeRobotDatasetMetadata` or `LeRobotDataset` (anything with `.root`), or the
            dataset's root directory.
    """
    # A Path has a `.root` too (its anchor, "/"), so test for paths first.
    is_path = isinstance(ds_meta_or_root, str | os.PathLike)
    root = ds_meta_or_root if is_path else ds_meta_or_root.root
    info = read_camera_info(root)
    if info is None or "camera" not in info:
        return None
    camera = info["camera"]
    return [float(v) for v in camera["position"]] + [float(v) for v in camera["quaternion_wxyz"]]
