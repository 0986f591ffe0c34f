"""What the tool's own pixels do to a policy: an evaluation in view against one with the tool hidden throughout.

Both evaluations share their trial seeds, so at the first control step the scene, the sphere and the robot
state are the same and the frames differ only in the tool's pixels (`--env.hide_tool_from_step=0` draws the
frames without it). Per pair of runs this prints:

- how far each attention point moves at that first step when the tool is taken out of the frame, in pixels of
  the 64x64 image (mean over trials; the largest point's mean, and the mean over the k points);
- how far apart the two rollouts' tool tips are after 1, 10 and 30 steps (mm, mean over trials), beside how
  far the tool moves in the first step in view: the first figure is what the missing pixels changed in the
  first action, the later ones how that grows once the rollouts no longer see the same frames;
- the minimum distance, hidden minus in view, paired by trial.

    python scripts/hidden_tool_effect.py outputs/demo/sarnn outputs/demo/sarnn-tool-hidden-0 \\
        outputs/demo/tairnn outputs/demo/tairnn-tool-hidden-0

`make demo ARGS=--hide_tool_from_step=0` and `make study ARGS=--hide_tool_from_step=0` write such pairs.
"""

import argparse
from pathlib import Path

import numpy as np

from lerobot_tairnn.trial_stats import (
    differing_run,
    format_paired,
    load_evaluation,
    paired_by_trial,
    paired_trials,
)

IMAGE_SIZE = 64  # attention points are fractions of the image; the policies see 64x64 frames
DIVERGENCE_STEPS = (1, 10, 30)


def tool_effect(in_view: dict, hidden: dict) -> dict:
    """The figures of one pair of runs (see the module docstring)."""
    pairs = paired_trials(in_view, hidden)
    if not pairs:
        raise ValueError("the two runs share no trial seed: evaluate both with the same --seed")
    shifts = []
    for seen, unseen in pairs:
        if seen["attention_points"] is None or unseen["attention_points"] is None:
            raise ValueError(f"trial {seen['seed']} has no attention points: evaluate with a TAIRNN or SARNN")
        first_seen = np.asarray(seen["attention_points"][0])
        first_unseen = np.asarray(unseen["attention_points"][0])
        shifts.append(np.linalg.norm(first_unseen - first_seen, axis=-1) * IMAGE_SIZE)
    shifts = np.stack(shifts)  # (trials, k)
    first_move = [
        np.linalg.norm(np.subtract(seen["tool_tip_m"][0], seen["initial_tool_tip_m"])) * 1000
        for seen, _ in pairs
    ]
    divergence = {}
    for step in DIVERGENCE_STEPS:
        gaps = [
            np.linalg.norm(np.subtract(seen["tool_tip_m"][step - 1], unseen["tool_tip_m"][step - 1])) * 1000
            for seen, unseen in pairs
            if len(seen["tool_tip_m"]) >= step and len(unseen["tool_tip_m"]) >= step
        ]
        divergence[step] = float(np.mean(gaps)) if gaps else float("nan")
    return {
        "model": in_view.get("model", "?"),
        "n": len(pairs),
        "point_shift_px": shifts.mean(axis=0),
        "first_move_mm": float(np.mean(first_move)),
        "divergence_mm": divergence,
        "paired": paired_by_trial(in_view, hidden),
    }


def effect_row(name: str, effect: dict) -> str:
    shifts = effect["point_shift_px"]
    divergence = " / ".join(f"{effect['divergence_mm'][s]:.2f}" for s in DIVERGENCE_STEPS)
    return (
        f"| {name} | {effect['model'].upper()} | {effect['n']} | {shifts.mean():.2f} (largest {shifts.max():.2f}) "
        f"| {effect['first_move_mm']:.2f} | {divergence} | {format_paired(effect['paired'])} |"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "runs", nargs="+", type=Path, help="IN_VIEW HIDDEN [IN_VIEW HIDDEN ...] evaluation folders"
    )
    args = parser.parse_args(argv)
    if len(args.runs) % 2:
        parser.error("give the runs in pairs: each in-view evaluation followed by its hidden-tool one")
    steps = " / ".join(map(str, DIVERGENCE_STEPS))
    print(
        "| run | model | trials | point shift at step 0 [px] | first move in view [mm] "
        f"| tip gap after {steps} steps [mm] | min distance, hidden - in view |"
    )
    print("|---|---|---|---|---|---|---|")
    for seen_dir, unseen_dir in zip(args.runs[::2], args.runs[1::2], strict=True):
        seen, unseen = load_evaluation(seen_dir), load_evaluation(unseen_dir)
        if seen.get("hide_tool_from_step") is not None:
            parser.error(f"{seen_dir} was evaluated with the tool hidden: put the in-view run first")
        if unseen.get("hide_tool_from_step") != 0:
            parser.error(
                f"{unseen_dir} was not evaluated with the tool hidden from step 0 "
                f"(hide_tool_from_step: {unseen.get('hide_tool_from_step')}), so its first frames show the tool"
            )
        if difference := differing_run(seen, unseen):
            parser.error(f"{seen_dir} and {unseen_dir} differ in {difference}")
        try:
            effect = tool_effect(seen, unseen)
        except ValueError as err:
            parser.error(f"{seen_dir} / {unseen_dir}: {err}")
        print(effect_row(seen_dir.name, effect))


if __name__ == "__main__":
    main()
