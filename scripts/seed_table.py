"""Mean and SD over training seeds of lerobot-tairnn-eval results, per model, with the paired difference.

One training run says little here: the same recipe on another training seed moves a model's mean minimum
distance by several millimetres. Give the evaluation folders of runs that differ only in their training seed
(the seed is read from each checkpoint's train_config.json); prints a markdown table with one row per run,
the mean ± SD over the runs of each model, and, for two models, the mean ± SE of the per-seed differences.
With --figure, also draws success rate and minimum distance against the number of demonstrations each run
was trained on (mean over the seeds, each run a dot), for evaluations of several demonstration counts.
With --pair_by recording, the runs are told apart and paired by the seed their demonstrations were recorded
with instead (`--recording_seed` of make demo / make study, read from the dataset's meta/camera_info.json):
how much the draw of the demonstrations moves each model, with the training seed held. With --pair_by both,
runs that differ in both (several training seeds on each of several recordings) fill a grid per model and for
the paired difference, and the spread over the largest complete grid is split into what the draw brings, what
the training seed brings, and what is left (trial_stats.seed_grid_markdown).

    python scripts/seed_table.py outputs/study/sarnn-45demos-paper outputs/study/tairnn-45demos-paper \
        outputs/seeds45/sarnn-2000-eval outputs/seeds45/tairnn-2000-eval
    python scripts/seed_table.py --pair_by recording outputs/study-r*/*-15demos-paper
    python scripts/seed_table.py --pair_by both outputs/rs*/*-15demos*-paper
"""

import argparse
import json
from pathlib import Path

from lerobot_tairnn.demo import dataset_episodes
from lerobot_tairnn.record import recorded_seed
from lerobot_tairnn.trial_stats import (
    format_difference,
    format_mean_sd,
    format_rate_mean_sd,
    load_evaluation,
    over_training_seeds,
    seed_grid_markdown,
)


def training_run(checkpoint: str | None, eval_dir: Path) -> tuple[int | None, int | None, int | None]:
    """(training seed, demonstrations trained on, their recording seed) from the checkpoint's
    train_config.json and its dataset's meta/info.json and meta/camera_info.json. A relative path is tried
    from the working directory and from each folder above `eval_dir` (make demo and make study write paths
    relative to theirs); None for what cannot be found."""
    if not checkpoint:
        return None, None, None
    bases = [Path.cwd(), *eval_dir.resolve().parents] if not Path(checkpoint).is_absolute() else [Path("/")]
    for base in bases:
        config_path = base / checkpoint / "train_config.json"
        if config_path.is_file():
            config = json.loads(config_path.read_text())
            seed = config.get("seed")
            root = (config.get("dataset") or {}).get("root")
            roots = [b / root for b in (base, Path.cwd()) if dataset_episodes(b / root)] if root else []
            demos = dataset_episodes(roots[0]) if roots else None
            recording = recorded_seed(roots[0]) if roots else None
            return (None if seed is None else int(seed)), demos, recording
    return None, None, None


def load_run(eval_dir: Path, pair_by: str = "training") -> dict:
    """The evaluation with the seed it is told apart by (`pair_by`: its training seed or its recording's)."""
    table = load_evaluation(eval_dir)
    training_seed, demos, recording_seed = training_run(table.get("checkpoint"), eval_dir)
    seed = recording_seed if pair_by == "recording" else training_seed
    other = training_seed if pair_by == "recording" else recording_seed
    return {
        "model": table["model"],
        "seed": seed,
        "other_seed": other,
        "seeds": (recording_seed, training_seed),
        "demos": demos,
        "table": table,
    }


def draw(runs: list[dict], path: Path) -> None:
    from lerobot_tairnn.figures import plot_data_efficiency

    unknown = [r for r in runs if r["demos"] is None]
    if unknown:
        raise SystemExit(
            "--figure needs each run's number of demonstrations, read from its checkpoint's dataset; not "
            f"found for {len(unknown)} run(s) (is the dataset's meta/info.json where train_config.json says?)"
        )
    level = runs[0]["table"].get("distractors", "paper")
    rows = [{**r, "distractors": r["table"].get("distractors", "paper")} for r in runs]
    print(f"wrote {plot_data_efficiency(rows, path, level)}")


def markdown(runs: list[dict], pooled: dict, pair_by: str = "training") -> str:
    kind, other = ("Recording", "training") if pair_by == "recording" else ("Training", "recording")
    lines = [
        f"| Model | {kind} seed | Min. distance [mm] | Success | Steps to min. | ({other} seed) |",
        "|---|---|---|---|---|---|",
    ]

    def seed_cell(seed: int | None) -> str:
        return "?" if seed is None else str(seed)

    for run in sorted(runs, key=lambda r: (r["model"], r["seed"] is None, r["seed"] or 0)):
        o = run["table"]["overall"]
        lines.append(
            f"| {run['model']} | {seed_cell(run['seed'])} "
            f"| {format_mean_sd(o['min_distance_mm'], 2)} | {100 * o['success_rate']:.0f} % "
            f"| {o['steps_to_min']['mean']:.1f} | {seed_cell(run.get('other_seed'))} |"
        )
    for model, stats in pooled["models"].items():
        lines.append(
            f"| **{model}, mean ± SD over {stats['runs']} run{'s' if stats['runs'] != 1 else ''}** | "
            f"| **{format_mean_sd(stats['min_distance_mm'], 2)}** "
            f"| {format_rate_mean_sd(stats['success_rate'])} "
            f"| {format_mean_sd(stats['steps_to_min'], 1)} | |"
        )
    text = "\n".join(lines)
    diff = pooled["difference"]
    if diff:
        first, second = diff["models"]
        text += (
            f"\n\n{second} - {first}, min. distance over {kind.lower()} seeds {diff['seeds']}: "
            f"{format_difference(diff)} mm (mean ± SE of the per-seed differences)"
        )
    return text


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("eval_dirs", nargs="+", type=Path, help="folders written by lerobot-tairnn-eval")
    parser.add_argument(
        "--figure", type=Path, help="also draw success and min distance against demonstrations (PNG)"
    )
    parser.add_argument(
        "--pair_by",
        choices=("training", "recording", "both"),
        default="training",
        help="tell the runs apart and pair them by their training seed, their recording's seed, or both",
    )
    args = parser.parse_args()
    runs = [load_run(d, args.pair_by) for d in args.eval_dirs]
    settings = {(r["table"].get("distractors"), r["table"]["overall"]["n"]) for r in runs}
    if len(settings) > 1:
        print(f"warning: the evaluations differ in (distractors, trials): {sorted(settings, key=str)}\n")
    counts = sorted({r["demos"] for r in runs}, key=lambda n: (n is None, n or 0))
    for demos in counts:
        group = [r for r in runs if r["demos"] == demos]
        if len(counts) > 1:
            print(f"\n{demos if demos is not None else 'Unknown number of'} demonstrations:\n")
        if args.pair_by == "both":
            print(seed_grid_markdown(group))
        else:
            print(markdown(group, over_training_seeds(group), args.pair_by))
    if args.figure:
        draw(runs, args.figure)


if __name__ == "__main__":
    main()
