"""Do the attention points follow the tool over a stretch of the rollout? From lerobot-tairnn-eval runs.

The report's "Where the attention points look" fits each point's motion within a trial to the tool tip's image
motion over the whole 100-step rollout, where the tool rests most of the time. This fits it over the control
steps `--steps FIRST END` only (half-open), the fastest stretch of the approach for instance, and prints per run
the R² of each point (each trial's mean over the stretch removed, pooled over the trials) and how many reach the
report's threshold.

    python scripts/attention_tool_window.py outputs/demo/sarnn outputs/demo/tairnn --steps 10 20
"""

import argparse
from pathlib import Path

from lerobot_tairnn.trial_stats import FOLLOWS_R2, attention_follows, load_evaluation


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("runs", nargs="+", type=Path, help="lerobot-tairnn-eval output folders")
    parser.add_argument("--steps", nargs=2, type=int, default=[0, 100], metavar=("FIRST", "END"))
    args = parser.parse_args(argv)
    first, end = args.steps
    if not 0 <= first < end - 1:
        parser.error(f"--steps {first} {end}: FIRST must be at least 0 and END more than FIRST + 1")

    print(f"Tool-tip R² of each attention point's motion over control steps {first}-{end - 1}")
    print(f"| Run | Model | R² per point | Points with R² >= {FOLLOWS_R2} |")
    print("|---|---|---|---|")
    for run in args.runs:
        table = load_evaluation(run)
        follows = attention_follows(table["trials"], slice(first, end))
        if follows is None:
            raise SystemExit(f"{run}: fewer than two trials hold attention points and image positions")
        r2 = ", ".join(f"{v:.2f}" for v in follows["tool_r2"])
        print(f"| {run} | {table.get('model', '?').upper()} | {r2} | {follows['tool_points']} |")


if __name__ == "__main__":
    main()
