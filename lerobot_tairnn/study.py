"""`make study`: how SARNN and TAIRNN scale with the number of demonstrations, under three disturbance levels.

    python -m lerobot_tairnn.study [--output_dir outputs/study] [--demos 15 45 135] [--trials_per_area 10]

For each demonstration count N, records N expert episodes (distractors `paper`, the same seed base, so the
smaller datasets are prefixes of the larger ones), trains each model once on them with the quick configs
(for more steps the more demonstrations there are: `training_steps`, `--steps_growth`), and evaluates it
under distractors none / paper / strong:

    <out>/data/forceps<N>/                           the datasets
    <out>/train/<model>-<N>demos/                    the training runs
    <out>/<model>-<N>demos-<distractors>/table1.json the evaluations
    <out>/figures/data_efficiency_<distractors>.png  success rate and min distance vs N
    <out>/report.md                                  the data-efficiency tables, the per-area target check
                                                     "TAIRNN >= 80 % success in every area", stage times

Finished stages are reused. The run of `make demo` (`--demo_dir`, default outputs/demo) is reused for the
count it recorded (15 by default): same recorder, seed and configs, so it is the same experiment.
"""

import argparse
import datetime as dt
import json
import logging
import math
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lerobot_tairnn import demo, trial_stats
from lerobot_tairnn.record import simulation_mismatch
from lerobot_tairnn.training_jobs import TrainJob, checkpoint_path, configured_steps
from lerobot_tairnn.trial_stats import AREAS

SUCCESS_TARGET = 0.8  # the study's goal: TAIRNN succeeds in >= 80 % of the trials of every area

# With the preset's fixed steps, 135 demonstrations get a ninth of the passes over the data that 15 get (under
# one epoch), and TAIRNN trained twice as long on them came 6.9 mm closer (README). Steps grow instead by half
# the preset's for every tripling of the data (15 / 45 / 135 -> 1,500 / 2,250 / 3,000): as much as make
# study's 90 minutes allow.
BASE_DEMOS = 15
STEPS_GROWTH_PER_TRIPLING = 0.5

log = logging.getLogger("lerobot_tairnn.study")


def training_steps(preset_steps: int, demos: int, growth: float = STEPS_GROWTH_PER_TRIPLING) -> int:
    """Optimiser steps for `demos` demonstrations: the preset's at BASE_DEMOS or fewer, then `growth` times
    the preset's more for every tripling of the data (rounded to 50)."""
    if demos <= BASE_DEMOS:
        return preset_steps
    factor = 1 + growth * math.log(demos / BASE_DEMOS, 3)
    return int(round(preset_steps * factor / 50) * 50)


def study_training_steps(config_path: Path, demos: int, growth: float) -> int | None:
    """The steps a study run on `demos` demonstrations trains with the config at `config_path` (None: the
    config leaves LeRobot's default, which is kept)."""
    preset = configured_steps(config_path)
    return None if preset is None else training_steps(preset, demos, growth)


def run_name(model: str, demos: int, distractors: str) -> str:
    return f"{model}-{demos}demos-{distractors}"


def demo_run_reusable(
    demo_dir: Path, demos: int, seed: int, config_dir: Path | None, steps: dict[str, int] | None = None
) -> bool:
    """Whether `make demo` already recorded `demos` episodes with this seed and trained both models with the
    settings the configs hold now (and `steps[model]` optimiser steps, where given)."""
    data = Path(demo_dir) / "data"
    if demo.dataset_episodes(data) != demos:
        return False
    mismatch = simulation_mismatch(data)
    if mismatch:
        log.info("not reusing the demo's dataset %s: %s", data, mismatch)
        return False
    camera_info = data / "meta" / "camera_info.json"
    if camera_info.is_file():
        recorded_seed = json.loads(camera_info.read_text()).get("recording", {}).get("seed")
        if recorded_seed is not None and int(recorded_seed) != seed:
            return False
    for m in demo.MODELS:
        train_dir, config_path = Path(demo_dir) / "train" / m, demo.train_config_path(m, config_dir)
        job = TrainJob(m, data, train_dir, config_path, repo_id="", steps=(steps or {}).get(m))
        if not job.finished():
            return False
        problem = job.reuse_problem()
        if problem:
            log.info("not reusing the demo's run: %s", problem)
            return False
    return True


def adopt_demo_evaluation(
    demo_eval: Path,
    eval_dir: Path,
    checkpoint: Path,
    distractors: str,
    trials_per_area: int,
    seed: int,
    steps: int,
) -> bool:
    """Copy the demo's evaluation of `checkpoint` into `eval_dir` (without its saved frames) when it was made
    with the study's settings, so the study does not run it again. Returns whether it did."""
    settings = (checkpoint, distractors, trials_per_area, seed, steps)
    if demo.evaluation_complete(eval_dir, *settings, save_frames=False):
        return False
    if not demo.evaluation_complete(demo_eval, *settings, save_frames=False):
        return False
    if Path(eval_dir).exists():
        shutil.rmtree(eval_dir)
    shutil.copytree(demo_eval, eval_dir, ignore=shutil.ignore_patterns("frames"))  # copy2 keeps the mtimes
    log.info("copied the demo's evaluation %s to %s", demo_eval, eval_dir)
    return True


def per_area_success_check(table: dict[str, Any], target: float = SUCCESS_TARGET) -> tuple[bool, str]:
    """Whether every area reaches `target` success, and the per-area rates as text."""
    rates = [table["areas"].get(a, {}).get("success_rate", float("nan")) for a in AREAS]
    ok = all(r >= target for r in rates)
    return ok, " / ".join(trial_stats.format_rate(r) for r in rates)


def training_steps_text(train_steps: dict[int, dict[str, int | None]]) -> str:
    """', for 1500 / 2250 / 3000 optimiser steps with 15 / 45 / 135 demos' (per model where they differ)."""
    if not train_steps:
        return ""
    counts = sorted(train_steps)
    per_model = {m: [train_steps[n].get(m) for n in counts] for m in demo.MODELS}
    if any(None in steps for steps in per_model.values()):
        return ""
    numbers = " / ".join(map(str, counts))
    if len({tuple(steps) for steps in per_model.values()}) == 1:
        steps = " / ".join(map(str, next(iter(per_model.values()))))
        return f", for {steps} optimiser steps with {numbers} demonstrations"
    return (
        ", for "
        + "; ".join(
            f"{m.upper()} {' / '.join(map(str, steps))} optimiser steps" for m, steps in per_model.items()
        )
        + f" with {numbers} demonstrations"
    )


def write_study_report(output_dir: Path, rows: list[dict], timer: demo.StageTimer, settings: dict) -> Path:
    """`<out>/report.md` from the evaluations in `rows` (dicts with model, demos, distractors, table)."""
    from lerobot_tairnn.figures import plot_data_efficiency

    output_dir = Path(output_dir)
    (output_dir / "figures").mkdir(parents=True, exist_ok=True)
    levels = [lv for lv in demo.DISTRACTOR_LEVELS if any(r["distractors"] == lv for r in rows)]
    figure_paths = [
        plot_data_efficiency(rows, output_dir / "figures" / f"data_efficiency_{lv}.png", lv) for lv in levels
    ]
    by_key = {(r["model"], r["demos"], r["distractors"]): r["table"] for r in rows}
    demos_list = sorted({r["demos"] for r in rows})

    header = (
        "| Model | Demos | "
        + " | ".join(f"Success ({lv}) | Min distance [mm] ({lv})" for lv in levels)
        + " |"
    )
    lines = [
        "# Data efficiency and robustness: SARNN vs TAIRNN",
        "",
        f"Generated {dt.datetime.now().isoformat(timespec='seconds')} by `python -m lerobot_tairnn.study`.",
        "",
        f"- Machine: {demo.machine_description()}",
        f"- Demonstrations: {', '.join(map(str, demos_list))} scripted episodes recorded with distractors "
        f"`paper`, seed base {settings['seed']} (smaller datasets are prefixes of larger ones); each model "
        "trained once per count with configs/train_<model>_quick.json"
        + training_steps_text(settings.get("train_steps", {}))
        + ". One training seed per cell moves a model by several mm (README, Results): "
        "`python scripts/seed_table.py` pools the evaluations of runs on other seeds.",
        f"- Evaluation: 5 areas × {settings['trials_per_area']} trials × {settings['steps']} steps per "
        "disturbance level; identical initial conditions for every model and count.",
        "",
        "## Overall success rate and minimum distance (mean ± SD)",
        "",
        header,
        "|---|---|" + "---|---|" * len(levels),
    ]
    for model in demo.MODELS:
        for n in demos_list:
            cells = []
            for lv in levels:
                t = by_key.get((model, n, lv))
                if t is None:
                    cells += ["—", "—"]
                else:
                    o = t["overall"]
                    cells += [
                        trial_stats.format_rate(o["success_rate"]),
                        trial_stats.format_mean_sd(o["min_distance_mm"], 2),
                    ]
            lines.append(f"| {model.upper()} | {n} | " + " | ".join(cells) + " |")
    lines += ["", *[f"![data efficiency]({p.relative_to(output_dir)})" for p in figure_paths], ""]
    lines += [
        f"## Target: TAIRNN ≥ {100 * SUCCESS_TARGET:.0f} % success in every area",
        "",
        "| Model | Demos | Distractors | Success I / II / III / IV / V | Every area ≥ 80 % |",
        "|---|---|---|---|---|",
    ]
    for model in demo.MODELS:
        for n in demos_list:
            for lv in levels:
                t = by_key.get((model, n, lv))
                if t is None:
                    continue
                ok, text = per_area_success_check(t)
                lines.append(f"| {model.upper()} | {n} | {lv} | {text} | {'yes' if ok else 'no'} |")
    met = [
        (n, lv)
        for n in demos_list
        for lv in levels
        if (t := by_key.get(("tairnn", n, lv))) is not None and per_area_success_check(t)[0]
    ]
    lines += [
        "",
        "TAIRNN meets the target with: "
        + (", ".join(f"{n} demos / {lv}" for n, lv in met) if met else "none of the runs")
        + ".",
        "",
        "## Stages",
        "",
        demo.stage_table(timer.stages, timer.ran),
        "",
    ]
    path = output_dir / "report.md"
    path.write_text("\n".join(lines))
    return path


def run_study(
    output_dir: Path,
    demos: Sequence[int] = (15, 45, 135),
    levels: Sequence[str] = demo.DISTRACTOR_LEVELS,
    trials_per_area: int = 10,
    seed: int = 0,
    steps: int = 100,
    batch_size: int = 5,
    demo_dir: Path | None = Path("outputs/demo"),
    config_dir: Path | None = None,
    force: bool = False,
    steps_growth: float = STEPS_GROWTH_PER_TRIPLING,
) -> Path:
    """The whole `make study` pipeline; returns the report path. `steps` is per evaluation trial; the
    training steps follow `training_steps` with `steps_growth` (0: the presets' steps for every count)."""
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    timer = demo.StageTimer(output_dir)
    rows = []
    train_steps = {}
    for n in demos:
        train_steps[n] = {
            m: study_training_steps(demo.train_config_path(m, config_dir), n, steps_growth)
            for m in demo.MODELS
        }
        reuse_demo = (
            demo_dir is not None
            and not force
            and demo_run_reusable(demo_dir, n, seed, config_dir, train_steps[n])
        )
        if reuse_demo:
            log.info("reusing the demo run in %s for %d demonstrations", demo_dir, n)
            train_dirs = {m: Path(demo_dir) / "train" / m for m in demo.MODELS}
        else:
            data_root = output_dir / "data" / f"forceps{n}"
            repo_id = f"local/forceps{n}"
            timer.run(
                f"record {n}",
                lambda r=data_root, n=n, rid=repo_id: demo.record_dataset(r, n, seed, force, rid),
            )
            train_dirs = {m: output_dir / "train" / f"{m}-{n}demos" for m in demo.MODELS}
            jobs = [
                TrainJob(
                    m,
                    data_root,
                    train_dirs[m],
                    demo.train_config_path(m, config_dir),
                    repo_id,
                    train_steps[n][m],
                )
                for m in demo.MODELS
            ]
            timer.run(f"train {n}", lambda jobs=jobs: demo.train_models(jobs, force))
        for lv in levels:
            for m in demo.MODELS:
                eval_dir = output_dir / run_name(m, n, lv)
                if reuse_demo:
                    adopt_demo_evaluation(
                        Path(demo_dir) / demo.eval_dir_name(m, lv),
                        eval_dir,
                        checkpoint_path(train_dirs[m]),
                        lv,
                        trials_per_area,
                        seed,
                        steps,
                    )
                timer.run(
                    f"eval {m} {n} ({lv})",
                    lambda m=m, d=eval_dir, lv=lv, td=train_dirs: demo.evaluate_model(
                        checkpoint_path(td[m]),
                        d,
                        lv,
                        trials_per_area,
                        seed,
                        steps,
                        save_frames=False,
                        batch_size=batch_size,
                        force=force,
                    ),
                )
                rows.append(
                    {
                        "model": m,
                        "demos": n,
                        "distractors": lv,
                        "table": demo.load_json(eval_dir / "table1.json"),
                    }
                )
    settings = {"trials_per_area": trials_per_area, "seed": seed, "steps": steps, "train_steps": train_steps}
    report = write_study_report(output_dir, rows, timer, settings)
    log.info("report: %s", report)
    return report


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--output_dir", type=Path, default=Path("outputs/study"))
    parser.add_argument("--demos", type=int, nargs="+", default=[15, 45, 135], help="demonstration counts")
    parser.add_argument(
        "--demo_dir",
        type=Path,
        default=Path("outputs/demo"),
        help="a `make demo` output to reuse for its demonstration count",
    )
    parser.add_argument(
        "--steps_growth",
        type=float,
        default=STEPS_GROWTH_PER_TRIPLING,
        help="training steps added per tripling of the demonstrations, as a share of the preset's "
        "(0.5: 1,500 / 2,250 / 3,000 for 15 / 45 / 135; 0 trains every count for the preset's steps)",
    )
    demo.add_run_arguments(parser)
    args = parser.parse_args(argv)
    demo.setup_logging()
    report = run_study(
        args.output_dir,
        args.demos,
        args.levels,
        args.trials_per_area,
        args.seed,
        args.steps,
        args.batch_size,
        args.demo_dir,
        args.config_dir,
        args.force,
        args.steps_growth,
    )
    print(f"wrote {report}")


if __name__ == "__main__":
    main()
