"""What the tool's own pixels do to a policy's actions along the demonstrations, with no feedback.

A closed-loop evaluation with the tool hidden (`--env.hide_tool_from_step=0`) mixes two things: what the
missing pixels change in each action, and how the changed actions take the rollout to states the policy never
saw. This script takes the second away. The recorder is deterministic and its expert acts on the state alone,
so two recordings with the same seed, one made with `--env.hide_tool_from_step=0` (or over a window of steps,
adding `--env.hide_tool_until_step=M`), hold the same states and actions and differ only in the tool's pixels
(checked). Each checkpoint runs along every demonstration twice, from the episode start with a zero recurrent
state, as at evaluation (`select_action`, the episodes as the rows of one batch): once on the frames in view,
once on the frames without the tool (as LeRobot decodes them from the recordings' video), the states being the
recorded ones.
Per model this prints, over the first `--steps` control steps (the approach takes 28-37):

- how far the predicted next tool-tip position is from the demonstrated one, in view and hidden (mm);
- how far the demonstration moves in a step, and how far along that motion the prediction goes (its
  progress), in view and hidden (mm);
- the change hidden minus in view of the predicted position (mm): its size, its part along the demonstrated
  motion of that step (negative: less progress towards where the demonstration went; in how many steps) and
  across it;
- how far the attention points move (pixels of the 64x64 frame, mean over the k points);
- those by stretch of steps, to show whether the change grows as the recurrent state carries the frames
  without the tool; for a recording hidden over a window (or from a later step), also the steps before, inside
  and after it, to show whether the change outlasts the window once the tool is back.

    lerobot-tairnn-record --dataset.repo_id=local/forceps15 --dataset.root=outputs/hidden15 \\
        --dataset.num_episodes=15 --seed=0 --env.hide_tool_from_step=0
    python scripts/open_loop_tool_effect.py --in_view outputs/demo/data --hidden outputs/hidden15 \\
        outputs/demo/train/sarnn/checkpoints/last/pretrained_model \\
        outputs/demo/train/tairnn/checkpoints/last/pretrained_model

(add the recorder flags the in-view recording was made with, `--env.initial_areas=cycle` say: the script stops
when the two recordings' settings differ in anything but the hidden tool). With `--env.hide_tool_until_step=20`
beside `--env.hide_tool_from_step=0`, the hidden recording has the tool back from step 20.
"""

import argparse
from pathlib import Path

import numpy as np
import torch

from lerobot_tairnn.camera_info import read_camera_info
from lerobot_tairnn.env_config import ToolHiddenWindow
from lerobot_tairnn.evaluate import load_policy
from lerobot_tairnn.record import stored_env_setting

IMAGE_SIZE = 64  # attention points are fractions of the image; the policies see 64x64 frames
STRETCHES = ((0, 10), (10, 20), (20, 40))  # control steps, half-open
MIN_MOTION_MM = 0.5  # a demonstrated step shorter than this has no direction to measure progress along
HIDE_TOOL_SETTINGS = ("hide_tool_from_step", "hide_tool_until_step")


def check_pair(in_view_root: Path, hidden_root: Path) -> ToolHiddenWindow:
    """The window of steps the `--hidden` recording leaves the tool out over; stop unless the two recordings
    differ only in that."""
    infos = {}
    for name, root in (("--in_view", in_view_root), ("--hidden", hidden_root)):
        info = read_camera_info(root)
        if info is None:
            raise SystemExit(f"{name} {root}: no meta/camera_info.json; pass lerobot-tairnn-record datasets")
        infos[name] = info
    view, hidden = infos["--in_view"], infos["--hidden"]
    if ToolHiddenWindow.of_table(view["env"]) is not None:
        raise SystemExit(f"--in_view {in_view_root} was recorded with the tool hidden; pass one in view")
    window = ToolHiddenWindow.of_table(hidden["env"])
    if window is None:
        raise SystemExit(
            f"--hidden {hidden_root} was recorded with the tool in view: record it with "
            "--env.hide_tool_from_step=N (and --env.hide_tool_until_step=M for a window)"
        )
    # a setting one recording predates reads as the value recordings had before it
    keys = (set(view["env"]) | set(hidden["env"])) - set(HIDE_TOOL_SETTINGS)
    other = sorted(k for k in keys if stored_env_setting(view, k) != stored_env_setting(hidden, k))
    seeds = [[e["seed"] for e in info["recording"]["episodes"]] for info in (view, hidden)]
    if other or seeds[0] != seeds[1]:
        differs = ", ".join(other) if other else "the episodes' seeds"
        raise SystemExit(
            f"The recordings differ in {differs}: record --hidden with the in-view recording's --seed, "
            f"--dataset.num_episodes and env flags, adding only {' '.join(window.env_flags())}."
        )
    return window


def stretches(steps: int, window: ToolHiddenWindow) -> list[tuple[int, int]]:
    """The stretches of control steps (half-open) to report: all of them, the fixed STRETCHES and, for a
    window that starts after step 0 or has the tool back before the end, the steps before, inside and after
    it."""
    bounds = [(0, steps)] + [(a, min(b, steps)) for a, b in STRETCHES if a < steps]
    if window.until_step is not None or window.from_step > 0:
        until = steps if window.until_step is None else min(window.until_step, steps)
        bounds += [(0, min(window.from_step, steps)), (window.from_step, until), (until, steps)]
    return list(dict.fromkeys((first, end) for first, end in bounds if first < end))


def load_episodes(root: Path, repo_id: str, steps: int) -> dict[str, torch.Tensor]:
    """The first `steps` frames, states and actions of every episode: (episodes, steps, ...)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    dataset = LeRobotDataset(repo_id, root=root)
    episodes = dataset.meta.episodes
    shortest = min(episodes["length"])
    if shortest < steps:
        raise SystemExit(
            f"{root}: the shortest episode has {shortest} frames; pass --steps {shortest} or fewer"
        )
    rows = {"observation.image": [], "observation.state": [], "action": []}
    for start in episodes["dataset_from_index"]:
        frames = [dataset[start + t] for t in range(steps)]
        for key, values in rows.items():
            values.append(torch.stack([f[key] for f in frames]))
    return {key: torch.stack(values) for key, values in rows.items()}


def rollout(policy_path: str, episodes: dict[str, torch.Tensor]) -> tuple[np.ndarray, np.ndarray]:
    """Predicted next positions (episodes, steps, 3) in m and attention points (episodes, steps, k, 2) of the
    checkpoint run along the recorded frames and states."""
    policy, preprocessor, postprocessor, cfg = load_policy(policy_path)
    policy.reset()
    positions, points = [], []
    for t in range(episodes["action"].shape[1]):
        batch = preprocessor(
            {
                cfg.image_key: episodes["observation.image"][:, t],
                "observation.state": episodes["observation.state"][:, t],
            }
        )
        # under autocast for a checkpoint trained with it, as lerobot-eval and lerobot-tairnn-eval run it
        with torch.inference_mode(), torch.autocast(device_type="cpu", enabled=bool(cfg.use_amp)):
            action = postprocessor(policy.select_action(batch))
        positions.append(action[:, :3].float().numpy())
        points.append(policy.last_attention["points"].float().numpy())
    return np.stack(positions, axis=1), np.stack(points, axis=1)


def run_label(path: str) -> str:
    """The training run's folder for `<run>/checkpoints/<step>/pretrained_model`, else the path as given."""
    parts = Path(path).parts
    if len(parts) >= 4 and parts[-1] == "pretrained_model" and parts[-3] == "checkpoints":
        return parts[-4]
    return path


def effect(view: tuple, hidden: tuple, episodes: dict[str, torch.Tensor], steps: slice) -> dict[str, float]:
    """The figures of the module docstring over the control steps `steps`, in mm and pixels."""
    state = episodes["observation.state"][:, steps, :3].numpy() * 1000
    target = episodes["action"][:, steps, :3].numpy() * 1000
    view_mm, hidden_mm = view[0][:, steps] * 1000, hidden[0][:, steps] * 1000
    change = hidden_mm - view_mm
    motion = target - state
    length = np.linalg.norm(motion, axis=-1, keepdims=True)
    moving = length[..., 0] >= MIN_MOTION_MM
    direction = motion / np.maximum(length, 1e-9)
    along = (change * direction).sum(-1)
    across = np.linalg.norm(change - along[..., None] * direction, axis=-1)

    def moving_mean(values: np.ndarray) -> float:
        return float(values[moving].mean()) if moving.any() else float("nan")

    return {
        "error_in_view_mm": float(np.linalg.norm(view_mm - target, axis=-1).mean()),
        "error_hidden_mm": float(np.linalg.norm(hidden_mm - target, axis=-1).mean()),
        "demonstrated_step_mm": moving_mean(length[..., 0]),
        "progress_in_view_mm": moving_mean(((view_mm - state) * direction).sum(-1)),
        "progress_hidden_mm": moving_mean(((hidden_mm - state) * direction).sum(-1)),
        "change_mm": float(np.linalg.norm(change, axis=-1).mean()),
        "along_mm": moving_mean(along),
        "less_progress": moving_mean(along < 0),
        "across_mm": moving_mean(across),
        "point_shift_px": float(
            (np.linalg.norm(hidden[1][:, steps] - view[1][:, steps], axis=-1) * IMAGE_SIZE).mean()
        ),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("checkpoints", nargs="+", help="pretrained_model folders (or Hub ids)")
    parser.add_argument("--in_view", type=Path, required=True, help="the recording with the tool in view")
    parser.add_argument(
        "--hidden",
        type=Path,
        required=True,
        help="the same recording, the tool hidden from a step on or over a window of steps",
    )
    parser.add_argument("--repo_id", default="local/forceps15")
    parser.add_argument("--steps", type=int, default=40, help="control steps from each episode's start")
    args = parser.parse_args(argv)

    window = check_pair(args.in_view, args.hidden)
    view_episodes = load_episodes(args.in_view, args.repo_id, args.steps)
    hidden_episodes = load_episodes(args.hidden, args.repo_id, args.steps)
    for key in ("observation.state", "action"):
        if not torch.equal(view_episodes[key], hidden_episodes[key]):
            raise SystemExit(f"The recordings' {key} differ: they are not the same demonstrations")
    n = view_episodes["action"].shape[0]
    print(
        f"{n} demonstrations, steps 0-{args.steps - 1}, the tool hidden {window.phrase}; hidden minus in view, "
        "means over episodes and steps"
    )
    print(
        "| Run | Steps | Error in view / hidden [mm] | Demonstrated step [mm] | Progress in view / hidden [mm] "
        "| Change [mm] | Along (less progress) / across [mm] | Point shift [px] |"
    )
    print("|---" * 8 + "|")
    for path in args.checkpoints:
        view = rollout(path, view_episodes)
        hidden = rollout(path, hidden_episodes)
        for first, end in stretches(args.steps, window):
            e = effect(view, hidden, view_episodes, slice(first, end))
            print(
                f"| {run_label(path)} | {first}-{end - 1} | {e['error_in_view_mm']:.2f} / "
                f"{e['error_hidden_mm']:.2f} | {e['demonstrated_step_mm']:.2f} | {e['progress_in_view_mm']:.2f} / "
                f"{e['progress_hidden_mm']:.2f} | {e['change_mm']:.2f} | {e['along_mm']:+.2f} "
                f"({e['less_progress']:.0%}) / {e['across_mm']:.2f} | {e['point_shift_px']:.2f} |"
            )


if __name__ == "__main__":
    main()
