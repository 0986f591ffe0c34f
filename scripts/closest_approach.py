"""Where the tool tip is when it comes closest to the sphere, per initial area, from lerobot-tairnn-eval runs.

Prints, per area, the mean minimum distance and the mean offset of the tool tip from the sphere's start
position at the step of that minimum, in mm, in the robot base frame: +x is image right, +y the far side of
the mat (the top of the image), +z up. The mean of |offset| per axis follows, and how many trials had the tool
out of the camera's view at some step up to the minimum. A negative y in the top areas II and III means the
tool stopped short of the sphere, on the camera's side of it.

The last column says when the tool first comes to rest (under 0.6 mm a step, averaged over three steps, after
the first 12) and how far from the sphere it is then, medians over the area's trials. The demonstrations'
approach ends with a pause at the sphere after 28-37 steps (the recorder's `--expert.approach_steps`): a
policy that rests at about that step whether or not it has arrived keeps time rather than aiming.

    python scripts/closest_approach.py outputs/demo/sarnn outputs/demo/tairnn
"""

import argparse
from pathlib import Path

import numpy as np

from lerobot_tairnn.trial_stats import AREAS, load_evaluation

REST_SPEED_MM = 0.6  # per control step; the demonstrations' approach moves 1-6 mm a step
REST_AFTER_STEPS = 12  # the start of a rollout can be slow too


def first_rest(trial: dict) -> tuple[int, float]:
    """The step at which the tool first comes to rest, and its distance from the sphere there (mm); the last
    step and its distance if it never rests."""
    tips = np.array([trial["initial_tool_tip_m"], *trial["tool_tip_m"]])
    speed_mm = np.linalg.norm(np.diff(tips, axis=0), axis=1) * 1000
    smooth = np.convolve(speed_mm, np.ones(3) / 3, mode="same")
    resting = np.flatnonzero(smooth[REST_AFTER_STEPS:] < REST_SPEED_MM)
    step = REST_AFTER_STEPS + int(resting[0]) + 1 if len(resting) else len(speed_mm)
    return step, float(trial["distance_mm"][step - 1])


def closest_offsets(trials: list[dict]) -> dict[str, dict]:
    """Per area: n, mean minimum distance (mm), mean and mean absolute tip-minus-sphere offset (mm, xyz) at
    each trial's closest step, and how many trials lost the tool from view up to it."""
    rows: dict[str, list] = {}
    for trial in trials:
        step = trial["steps_to_min"]  # 0: it never got closer than its start pose
        tip = np.array(trial["tool_tip_m"][step - 1] if step else trial["initial_tool_tip_m"])
        offset_mm = (tip - np.array(trial["sphere_position_m"])) * 1000
        out_of_view = not all(trial["tool_in_view"][:step])
        rows.setdefault(trial["area"], []).append(
            (trial["min_distance_mm"], offset_mm, out_of_view, *first_rest(trial))
        )
    summary = {}
    for area in sorted(rows, key=AREAS.index):
        distances, offsets, out, rest_steps, rest_distances = zip(*rows[area], strict=True)
        offsets = np.stack(offsets)
        summary[area] = {
            "n": len(distances),
            "min_distance_mm": float(np.mean(distances)),
            "offset_mm": offsets.mean(0).tolist(),
            "abs_offset_mm": np.abs(offsets).mean(0).tolist(),
            "out_of_view_before_min": int(sum(out)),
            "first_rest_step": float(np.median(rest_steps)),
            "distance_at_first_rest_mm": float(np.median(rest_distances)),
        }
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("eval_dirs", nargs="+", type=Path, help="folders holding a table1.json")
    for eval_dir in parser.parse_args().eval_dirs:
        table = load_evaluation(eval_dir)
        print(f"{eval_dir} ({table.get('model')}, {table.get('distractors')})")
        print(
            "| Area | n | Min. distance | Offset x / y / z at the minimum | Mean abs. offset | Out of view by then "
            "| First rest: step, distance left |"
        )
        print("|---|---|---|---|---|---|---|")
        for area, s in closest_offsets(table["trials"]).items():
            offset = " / ".join(f"{v:+.1f}" for v in s["offset_mm"])
            absolute = " / ".join(f"{v:.1f}" for v in s["abs_offset_mm"])
            print(
                f"| {area} | {s['n']} | {s['min_distance_mm']:.2f} mm | {offset} mm | {absolute} mm | "
                f"{s['out_of_view_before_min']} | {s['first_rest_step']:.0f}, {s['distance_at_first_rest_mm']:.1f} mm |"
            )


if __name__ == "__main__":
    main()
