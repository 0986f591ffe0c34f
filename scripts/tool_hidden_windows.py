"""What hiding the tool over each stretch of an approach costs a checkpoint, paired by trial with it in view.

`lerobot-tairnn-eval --env.hide_tool_from_step=A [--env.hide_tool_until_step=B]` leaves the tool out of the
frames from step A (up to step B, where it comes back). Give one checkpoint's in-view evaluation first and its
hidden-tool ones after it, all with the same trials (the same `--seed` and trials per area; the checkpoint's
path is compared resolved, a relative one from the working directory). Prints a markdown row per evaluation:
which steps lost the tool, the minimum distance (mean ± SD over the trials), the success rate, and the
minimum distance minus the in-view run's, trial by trial (mean ± SE; in how many trials it came closer).

    python scripts/tool_hidden_windows.py outputs/demo/tairnn outputs/eval/tairnn-hidden-0-20 \
        outputs/eval/tairnn-hidden-20

`make demo` / `make study ARGS="--hide_tool_windows 0 0-20 20"` make these evaluations for every run and put
the same comparison in their reports.
"""

import argparse
from pathlib import Path

from lerobot_tairnn.env_config import ToolHiddenWindow
from lerobot_tairnn.trial_stats import (
    differing_run,
    format_mean_sd,
    format_paired,
    format_rate,
    load_evaluation,
    paired_by_trial,
)


def hidden_steps(table: dict) -> str:
    """ "in view", "from step 20" or "steps 0-19": the control steps whose frames left the tool out."""
    window = ToolHiddenWindow.of_table(table)
    return "in view" if window is None else window.steps_text


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("in_view", type=Path, help="the checkpoint's evaluation with the tool in view")
    parser.add_argument("hidden", nargs="+", type=Path, help="its evaluations with the tool hidden")
    args = parser.parse_args(argv)
    seen = load_evaluation(args.in_view)
    if seen.get("hide_tool_from_step") is not None:
        parser.error(
            f"{args.in_view} was evaluated with the tool hidden ({hidden_steps(seen)}): "
            "put the in-view run first"
        )
    print(
        f"{seen.get('model', '?').upper()}, {seen.get('checkpoint')}, distractors `{seen.get('distractors')}`"
    )
    print("| Tool hidden | Min. distance | Success | Minus in view, paired by trial |")
    print("|---|---|---|---|")
    overall = seen["overall"]
    print(
        f"| in view | {format_mean_sd(overall['min_distance_mm'], 2)} mm "
        f"| {format_rate(overall['success_rate'])} | |"
    )
    for run in args.hidden:
        table = load_evaluation(run)
        if difference := differing_run(seen, table):
            parser.error(f"{args.in_view} and {run} differ in {difference}")
        paired = paired_by_trial(seen, table)
        if paired is None or paired["n"] != len(seen["trials"]):
            parser.error(f"{run} does not hold {args.in_view}'s trials: evaluate both with the same --seed")
        print(
            f"| {hidden_steps(table)} | {format_mean_sd(table['overall']['min_distance_mm'], 2)} mm "
            f"| {format_rate(table['overall']['success_rate'])} | {format_paired(paired)} |"
        )


if __name__ == "__main__":
    main()
