"""`make study`: how SARNN and TAIRNN scale with the number of demonstrations, under three disturbance levels.

    python -m lerobot_tairnn.study [--output_dir outputs/study] [--demos 15 45 135] [--trials_per_area 10]
                                   [--training_seeds 1000 2000 3000] [--constant_query]
                                   [--hide_tool_from_step N] [--hide_tool_windows N[-M] ...]
                                   [--recording_seed R | --recording_seeds R1 R2 ...]

For each demonstration count N, records N expert episodes (distractors `paper`, the same seed base, so the
smaller datasets are prefixes of the larger ones), trains each model once on them with the quick configs
(for more steps the more demonstrations there are: `training_steps`, `--steps_growth`), and evaluates it
under distractors none / paper / strong, each run's evaluations starting as soon as it has trained:

    <out>/data/forceps<N>/                           the datasets
    <out>/train/<model>-<N>demos/                    the training runs
    <out>/<model>-<N>demos-<distractors>/table1.json the evaluations
    <out>/figures/data_efficiency_<distractors>.png  success rate and min distance vs N
    <out>/report.md                                  the data-efficiency tables, the per-area target check
                                                     "TAIRNN >= 80 % success in every area", stage times

With `--training_seeds`, every model and count is trained once per seed (runs on a seed other than the
configs' own get `-seed<S>` in their folder names: `<out>/train/<model>-<N>demos-seed<S>/`,
`<out>/<model>-<N>demos-seed<S>-<distractors>/`), and the report gives the mean and SD over the runs, each
run per seed, and the TAIRNN - SARNN difference paired by seed.

With `--constant_query`, every TAIRNN run is evaluated once more at every level with its queries reading a
constant position instead of the tool's (`--policy.query_position=constant`, the ablation `make demo` runs):
`<out>/tairnn-<N>demos[-seed<S>]-<distractors>-constant-query/`, paired by trial with the run's own
evaluation in the report.

With `--hide_tool_from_step N`, every run is evaluated once more under `paper` with the frames leaving the
tool out from control step N on (and, with `--constant_query`, every TAIRNN run with the constant query too):
`<out>/<model>-<N>demos[-seed<S>]-paper-tool-hidden-<N>[-constant-query]/`, paired by trial in the report
with the run's own evaluation and SARNN with TAIRNN. `--hide_tool_windows 0 0-20 20` does so once per window
(N-M: hidden over steps N to M - 1, the tool back from step M; folders `...-tool-hidden-<N>-<M>`), and the
report adds what each window costs each model, side by side (over the seeds, with several).

With `--initial_areas cycle`, the recordings start their episodes in areas I-V in turn (the recorder's
`--env.initial_areas=cycle`, 3 / 9 / 27 per area) instead of where each episode's seed draws them (15
episodes: 5 / 5 / 1 / 2 / 2); use its own `--output_dir`, since a recording is never reused with other areas.
Likewise `--recording_seed R` records with the recorder's `--seed=R` (default: `--seed`) while the evaluation
trials keep `--seed`: other demonstrations, the same trials. `--recording_seeds R1 R2 ...` runs the whole study
once per recording seed, in `<out>/recording<R>/` (each with its own report), and writes `<out>/report.md`
with each model's mean min distance per (recording seed, training seed) and the spread split between the two.

Finished stages are reused. The run of `make demo` (`--demo_dir`, default outputs/demo) is reused for the
count it recorded (15 by default): same recorder, seed and configs, so it is the same experiment.
"""

import argparse
import datetime as dt
import logging
import math
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lerobot_tairnn import demo, trial_stats
from lerobot_tairnn.env_config import ToolHiddenWindow
from lerobot_tairnn.evaluation_jobs import EvalJob, evaluation_complete
from lerobot_tairnn.record import simulation_mismatch
from lerobot_tairnn.training_jobs import TrainJob, checkpoint_path, configured_seed, configured_steps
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


def demo_run_reusable(
    demo_dir: Path,
    demos: int,
    seed: int,
    config_dir: Path | None,
    steps: dict[str, int] | None = None,
    train_flags: dict[str, tuple[str, ...]] | None = None,
    initial_areas: str = "random",
) -> bool:
    """Whether `make demo` already recorded `demos` episodes with this recording seed and `initial_areas` and
    trained both models with the settings the configs hold now (and `steps[model]` optimiser steps and the
    lerobot-train flags `train_flags[model]`, where given)."""
    data = Path(demo_dir) / "data"
    if demo.dataset_episodes(data) != demos:
        return False
    mismatch = demo.recording_mismatch(data, seed, initial_areas) or simulation_mismatch(data)
    if mismatch:
        log.info("not reusing the demo's dataset %s: %s", data, mismatch)
        return False
    for m in demo.MODELS:
        train_dir, config_path = Path(demo_dir) / "train" / m, demo.train_config_path(m, config_dir)
        job = TrainJob(
            m,
            data,
            train_dir,
            config_path,
            repo_id="",
            steps=(steps or {}).get(m),
            extra_args=(train_flags or {}).get(m, ()),
        )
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
    policy_overrides: dict[str, Any] | None = None,
    tool_hidden: ToolHiddenWindow | None = None,
) -> bool:
    """Copy the demo's evaluation of `checkpoint` into `eval_dir` (without its saved frames) when it was made
    with the study's settings, so the study does not run it again. Returns whether it did."""
    settings = (checkpoint, distractors, trials_per_area, seed, steps)
    options = {
        "save_frames": False,
        "policy_overrides": policy_overrides,
        "tool_hidden": tool_hidden,
    }
    if evaluation_complete(eval_dir, *settings, **options):
        return False
    if not evaluation_complete(demo_eval, *settings, **options):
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


def train_flags_text(train_flags: dict[str, Sequence[str]]) -> str:
    """', with `--policy.x=1` beyond the config for TAIRNN' for the models trained with extra flags."""
    given = [f"`{' '.join(flags)}` for {m.upper()}" for m, flags in train_flags.items() if flags]
    return f", with the lerobot-train flags {' and '.join(given)} beyond the config" if given else ""


def seeds_text(rows: list[dict]) -> str:
    """'training seed 1000' or 'training seeds 1000 / 2000 / 3000' of the study's runs."""
    seeds = sorted({r["seed"] for r in rows if r.get("seed") is not None})
    if not seeds:
        return "the configs' training seed"
    return f"training seed{'s' if len(seeds) > 1 else ''} {' / '.join(map(str, seeds))}"


def cell_text(runs: list[dict]) -> list[str]:
    """[success, min distance] of one model, count and level: one run's overall figures (SD over its
    trials), or for several training seeds the mean ± SD over the runs, each run counting once."""
    if not runs:
        return ["—", "—"]
    if len(runs) == 1:
        o = runs[0]["table"]["overall"]
        return [
            trial_stats.format_rate(o["success_rate"]),
            trial_stats.format_mean_sd(o["min_distance_mm"], 2),
        ]
    stats = next(iter(trial_stats.over_training_seeds(runs)["models"].values()))
    return [
        trial_stats.format_rate_mean_sd(stats["success_rate"]),
        trial_stats.format_mean_sd(stats["min_distance_mm"], 2),
    ]


def difference_text(runs: list[dict]) -> str:
    """TAIRNN - SARNN in mean min distance over the seeds both trained with: mean ± SE (n seeds)."""
    diff = trial_stats.over_training_seeds(runs)["difference"]
    if not diff:
        return "—"
    return f"{trial_stats.format_difference(diff)} mm ({len(diff['seeds'])})"


def pooled_area_success(runs: list[dict]) -> str:
    """'67 % / 50 % / ...': each area's successes over all trials of `runs`, as one pool."""
    if not runs:
        return "—"
    rates = []
    for area in AREAS:
        cells = [r["table"]["areas"].get(area) for r in runs]
        trials = sum(c["n"] for c in cells if c)
        successes = sum(c["success_rate"] * c["n"] for c in cells if c)
        rates.append(successes / trials if trials else float("nan"))
    return " / ".join(trial_stats.format_rate(r) for r in rates)


def table_head(*columns: str) -> list[str]:
    """The header and separator lines of a markdown table."""
    return ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]


def seed_sections(rows: list[dict], by_key: dict, levels: list[str], demos_list: list[int]) -> list[str]:
    """The report's sections for several training seeds: each run, the paired difference, the pooled
    per-area success."""
    lines = [
        "## Per training seed (min distance, mean ± SD over the trials; success)",
        "",
        *table_head("Model", "Demos", "Training seed", *levels),
    ]
    for model in demo.MODELS:
        for n in demos_list:
            for seed in sorted({r["seed"] for r in rows if r["model"] == model and r["demos"] == n}):
                cells = []
                for lv in levels:
                    run = [r for r in by_key.get((model, n, lv), []) if r["seed"] == seed]
                    o = run[0]["table"]["overall"] if run else None
                    cells.append(
                        f"{trial_stats.format_mean_sd(o['min_distance_mm'], 2)} mm, "
                        f"{trial_stats.format_rate(o['success_rate'])}"
                        if o
                        else "—"
                    )
                lines.append(f"| {model.upper()} | {n} | {seed} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "TAIRNN − SARNN in min distance, mean ± SE of the per-seed differences (seeds paired):",
        "",
        *table_head("Demos", *levels),
    ]
    for n in demos_list:
        cells = [
            difference_text(by_key.get(("sarnn", n, lv), []) + by_key.get(("tairnn", n, lv), []))
            for lv in levels
        ]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Success per area, all trials of all seeds pooled (I / II / III / IV / V):",
        "",
        *table_head("Model", "Demos", *levels),
    ]
    for model in demo.MODELS:
        for n in demos_list:
            cells = [pooled_area_success(by_key.get((model, n, lv), [])) for lv in levels]
            lines.append(f"| {model.upper()} | {n} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def constant_query_sections(rows: list[dict], ablation_rows: list[dict], levels: list[str]) -> list[str]:
    """The report's ablation: each TAIRNN run's evaluation with a constant query minus its own, paired by
    trial, per count, seed and level; with several seeds also the mean ± SE of the per-seed differences."""
    own = {(r["demos"], r["distractors"], r.get("seed")): r["table"] for r in rows if r["model"] == "tairnn"}
    paired: dict[tuple, dict] = {}
    for r in ablation_rows:
        key = (r["demos"], r["distractors"], r.get("seed"))
        if key in own and (p := trial_stats.paired_by_trial(own[key], r["table"])) is not None:
            paired[key] = p
    if not paired:
        return []
    demos_list = sorted({n for n, _, _ in paired})
    lines = [
        "## TAIRNN with a constant query",
        "",
        "Each TAIRNN run evaluated again on the same trials with its queries reading the centre of the data's "
        "positions whatever the tool does (`--policy.query_position=constant`): constant minus the run's own "
        "evaluation in min distance, paired by trial (mean ± SE; in how many trials the constant query came "
        "closer). Near zero: where the queries think the tool is does not change where the policy takes it.",
        "",
        *table_head("Demos", "Training seed", *levels),
    ]
    for n in demos_list:
        for seed in sorted({sd for count, _, sd in paired if count == n}, key=lambda sd: sd or 0):
            cells = [trial_stats.format_paired(paired.get((n, lv, seed))) for lv in levels]
            lines.append(f"| {n} | {seed} | " + " | ".join(cells) + " |")
    several = {
        (n, lv): [p["mean"] for (count, level, _), p in paired.items() if count == n and level == lv]
        for n in demos_list
        for lv in levels
    }
    if any(len(d) > 1 for d in several.values()):
        lines += [
            "",
            "Mean ± SE over the training seeds of the paired differences:",
            "",
            *table_head("Demos", *levels),
        ]
        for n in demos_list:
            cells = [seed_mean_cell(several[(n, lv)]) for lv in levels]
            lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def run_key(r: dict) -> tuple:
    """(model, demos, seed) of a report row, with "constant" added for a constant-query evaluation."""
    key = (r["model"], r["demos"], r.get("seed"))
    return key if r.get("query_position") is None else (*key, "constant")


def in_view_tables(rows: list[dict], ablation_rows: list[dict]) -> dict[tuple, dict]:
    """Every run's evaluation under `paper` with the tool in view, by `run_key` (`ablation_rows`: TAIRNN's
    with the constant query)."""
    tables = {run_key(r): r["table"] for r in rows if r["distractors"] == "paper"}
    return tables | {
        (*run_key(r), "constant"): r["table"] for r in ablation_rows if r["distractors"] == "paper"
    }


def seed_mean_cell(differences: Sequence[float]) -> str:
    """`"+0.40 ± 0.60 mm (2)"`: the mean ± SE of per-seed paired differences and how many seeds; "—" for none."""
    if not differences:
        return "—"
    return f"{trial_stats.format_difference(trial_stats.mean_se(differences))} mm ({len(differences)})"


def hidden_tool_sections(
    rows: list[dict], ablation_rows: list[dict], hidden_rows: list[dict], window: ToolHiddenWindow | None
) -> list[str]:
    """The report's evaluations with the tool hidden over `window` (the `hidden_rows` whose "tool_hidden" it
    is: the keys of `rows`, query_position and tool_hidden), each paired by trial with its run's own under
    `paper` (for the constant query: with the run's constant-query evaluation in view when there is one), and
    TAIRNN with SARNN."""
    hidden = {run_key(r): r["table"] for r in hidden_rows if r.get("tool_hidden") == window}
    if window is None or not hidden:
        return []
    in_view = in_view_tables(rows, ablation_rows)
    lines = [
        f"## With the tool hidden {window.phrase}",
        "",
        f"Every run evaluated again under `paper` on the same trials, with {demo.hidden_tool_explanation(window)} "
        "Differences in min distance are paired by trial (mean ± SE; in how many trials the second came closer).",
        "",
        *table_head(
            "Model",
            "Demos",
            "Training seed",
            "Success in view → hidden",
            "Min distance hidden [mm]",
            "Hidden minus in view",
        ),
    ]
    for name in sorted(hidden, key=lambda k: (k[1], k[2] or 0, k[0], len(k))):
        table, own = hidden[name], in_view.get(name)
        label = demo.HIDDEN_TOOL_RUNS[(name[0], "constant" if len(name) > 3 else None)]
        success = trial_stats.format_rate(own["overall"]["success_rate"]) if own else "—"
        paired = trial_stats.paired_by_trial(own, table) if own else None
        lines.append(
            f"| {label} | {name[1]} | {name[2]} | {success} → {trial_stats.format_rate(table['overall']['success_rate'])} "
            f"| {trial_stats.format_mean_sd(table['overall']['min_distance_mm'], 2)} "
            f"| {trial_stats.format_paired(paired)} |"
        )
    lines += [
        "",
        *table_head(
            "Demos",
            "Training seed",
            "TAIRNN minus SARNN, both hidden",
            "The constant query minus the paper's, hidden",
        ),
    ]
    for n, seed in sorted({(k[1], k[2]) for k in hidden}, key=lambda k: (k[0], k[1] or 0)):
        sarnn, tairnn = hidden.get(("sarnn", n, seed)), hidden.get(("tairnn", n, seed))
        constant = hidden.get(("tairnn", n, seed, "constant"))
        versus = trial_stats.paired_by_trial(sarnn, tairnn) if sarnn and tairnn else None
        query = trial_stats.paired_by_trial(tairnn, constant) if tairnn and constant else None
        lines.append(
            f"| {n} | {seed} | {trial_stats.format_paired(versus)} | {trial_stats.format_paired(query)} |"
        )
    return [*lines, ""]


def hidden_window_sections(
    rows: list[dict], ablation_rows: list[dict], hidden_rows: list[dict], windows: Sequence[ToolHiddenWindow]
) -> list[str]:
    """With several `windows`: what hiding the tool over each costs each run, side by side (hidden minus in
    view, paired by trial), and with several seeds the mean ± SE over them of those differences."""
    if len(windows) < 2:
        return []
    in_view = in_view_tables(rows, ablation_rows)
    paired: dict[tuple, dict] = {}  # (model's label, demos, seed, window) -> hidden minus in view
    for r in hidden_rows:
        own = in_view.get(run_key(r))
        if own is not None and (p := trial_stats.paired_by_trial(own, r["table"])) is not None:
            label = demo.HIDDEN_TOOL_RUNS[(r["model"], r.get("query_position"))]
            paired[(label, r["demos"], r.get("seed"), r["tool_hidden"])] = p
    if not paired:
        return []
    runs = sorted({k[:3] for k in paired}, key=lambda k: (k[1], k[0], k[2] or 0))
    columns = [f"Hidden {w.phrase}" for w in windows]
    lines = [
        "## What each window of hidden steps costs",
        "",
        "Every run's evaluation with the tool hidden over each window, minus its evaluation in view, in min "
        "distance, paired by trial (mean ± SE; in how many trials the hidden run came closer). The sections above "
        "give each window's evaluations in full.",
        "",
        *table_head("Model", "Demos", "Training seed", *columns),
    ]
    for label, n, seed in runs:
        cells = [trial_stats.format_paired(paired.get((label, n, seed, w))) for w in windows]
        lines.append(f"| {label} | {n} | {'—' if seed is None else seed} | " + " | ".join(cells) + " |")
    over_seeds = {
        (label, n, w): [
            p["mean"] for (lb, count, _, window), p in paired.items() if (lb, count, window) == (label, n, w)
        ]
        for label, n, _ in runs
        for w in windows
    }
    if any(len(d) > 1 for d in over_seeds.values()):
        lines += [
            "",
            "Mean ± SE over the training seeds of those differences (how many seeds):",
            "",
            *table_head("Model", "Demos", *columns),
        ]
        for label, n in dict.fromkeys((label, n) for label, n, _ in runs):
            cells = [seed_mean_cell(over_seeds[(label, n, w)]) for w in windows]
            lines.append(f"| {label} | {n} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def write_study_report(
    output_dir: Path,
    rows: list[dict],
    timer: demo.StageTimer,
    settings: dict,
    ablation_rows: Sequence[dict] = (),
    hidden_rows: Sequence[dict] = (),
) -> Path:
    """`<out>/report.md` from the evaluations in `rows` (dicts with model, demos, distractors, seed, table;
    several rows per model, count and level when the study trained several seeds), TAIRNN's evaluations
    with a constant query in `ablation_rows` (the same keys) and the evaluations with the tool hidden over
    each of `settings["hide_tool_windows"]` in `hidden_rows` (the same keys, query_position and
    tool_hidden)."""
    from lerobot_tairnn.figures import plot_data_efficiency

    output_dir = Path(output_dir)
    (output_dir / "figures").mkdir(parents=True, exist_ok=True)
    levels = [lv for lv in demo.DISTRACTOR_LEVELS if any(r["distractors"] == lv for r in rows)]
    windows = tuple(settings.get("hide_tool_windows", ()))
    figure_paths = [
        plot_data_efficiency(rows, output_dir / "figures" / f"data_efficiency_{lv}.png", lv) for lv in levels
    ]
    by_key: dict[tuple, list[dict]] = {}
    for r in rows:
        by_key.setdefault((r["model"], r["demos"], r["distractors"]), []).append(r)
    demos_list = sorted({r["demos"] for r in rows})
    several_seeds = any(len(runs) > 1 for runs in by_key.values())

    spread = (
        "mean ± SD over the training seeds, each run counting once"
        if several_seeds
        else "mean ± SD over the trials"
    )
    seed_note = (
        " (per seed and paired by seed below)."
        if several_seeds
        else ". One training seed per cell moves a model by several mm (README, Results): `--training_seeds "
        "1000 2000 3000` trains more, and `python scripts/seed_table.py` pools the evaluations of runs on other "
        "seeds."
    )
    lines = [
        "# Data efficiency and robustness: SARNN vs TAIRNN",
        "",
        f"Generated {dt.datetime.now().isoformat(timespec='seconds')} by `python -m lerobot_tairnn.study`.",
        "",
        f"- Machine: {demo.machine_description()}",
        f"- Demonstrations: {', '.join(map(str, demos_list))} scripted episodes recorded with distractors "
        f"`paper`, recording seed {settings.get('recording_seed', settings['seed'])} (smaller datasets are "
        "prefixes of larger ones), "
        f"{demo.areas_text(settings.get('initial_areas', 'random'))}; each model "
        f"trained with configs/train_<model>_quick.json on {seeds_text(rows)}"
        + training_steps_text(settings.get("train_steps", {}))
        + train_flags_text(settings.get("train_flags", {}))
        + seed_note,
        f"- Evaluation: 5 areas × {settings['trials_per_area']} trials × {settings['steps']} steps per "
        f"disturbance level, base seed {settings['seed']}; identical initial conditions for every model and "
        "count.",
        "",
        f"## Overall success rate and minimum distance ({spread})",
        "",
        *table_head(
            "Model", "Demos", *[f"{m} ({lv})" for lv in levels for m in ("Success", "Min distance [mm]")]
        ),
    ]
    for model in demo.MODELS:
        for n in demos_list:
            cells = [c for lv in levels for c in cell_text(by_key.get((model, n, lv), []))]
            lines.append(f"| {model.upper()} | {n} | " + " | ".join(cells) + " |")
    lines += ["", *[f"![data efficiency]({p.relative_to(output_dir)})" for p in figure_paths], ""]
    if several_seeds:
        lines += seed_sections(rows, by_key, levels, demos_list)
    seed_column = ["Training seed"] if several_seeds else []
    lines += [
        f"## Target: TAIRNN ≥ {100 * SUCCESS_TARGET:.0f} % success in every area",
        "",
        *table_head(
            "Model",
            "Demos",
            "Distractors",
            *seed_column,
            "Success I / II / III / IV / V",
            "Every area ≥ 80 %",
        ),
    ]
    met = []
    for model in demo.MODELS:
        for n in demos_list:
            for lv in levels:
                for run in sorted(by_key.get((model, n, lv), []), key=lambda r: r.get("seed") or 0):
                    ok, text = per_area_success_check(run["table"])
                    seed = f" {run.get('seed')} |" if several_seeds else ""
                    lines.append(f"| {model.upper()} | {n} | {lv} |{seed} {text} | {'yes' if ok else 'no'} |")
                    if ok and model == "tairnn":
                        met.append(
                            f"{n} demos / {lv}" + (f" (seed {run.get('seed')})" if several_seeds else "")
                        )
    lines += [
        "",
        "TAIRNN meets the target with: " + (", ".join(met) if met else "none of the runs") + ".",
        "",
        *constant_query_sections(rows, list(ablation_rows), levels),
        *[
            line
            for window in windows
            for line in hidden_tool_sections(rows, list(ablation_rows), list(hidden_rows), window)
        ],
        *hidden_window_sections(rows, list(ablation_rows), list(hidden_rows), windows),
        "## Stages",
        "",
        demo.stage_table(timer.stages, timer.ran),
        "",
    ]
    path = output_dir / "report.md"
    path.write_text("\n".join(lines))
    return path


def seed_tag(seed: int | None) -> str:
    """The suffix of a run's folders: none for the config's own training seed (None), `-seed<S>` otherwise."""
    return "" if seed is None else f"-seed{seed}"


def run_name(model: str, demos: int, distractors: str, seed: int | None = None) -> str:
    return f"{model}-{demos}demos{seed_tag(seed)}-{distractors}"


def evaluation_name(
    model: str,
    demos: int,
    distractors: str,
    seed: int | None = None,
    query_position: str | None = None,
    tool_hidden: ToolHiddenWindow | None = None,
) -> str:
    """A run's evaluation folder: `run_name`, then `-tool-hidden-<N>[-<M>]` and `-constant-query` when they
    apply."""
    hidden = "" if tool_hidden is None else f"-tool-hidden-{tool_hidden.tag}"
    return run_name(model, demos, distractors, seed) + hidden + ("-constant-query" if query_position else "")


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
    training_seeds: Sequence[int] | None = None,
    train_flags: dict[str, Sequence[str]] | None = None,
    constant_query: bool = False,
    hide_tool_windows: Sequence[ToolHiddenWindow] = (),
    initial_areas: str = "random",
    recording_seed: int | None = None,
    collect: list[dict] | None = None,
) -> Path:
    """The whole `make study` pipeline; returns the report path (and appends the report's rows of plain
    evaluations to `collect`, when given, for `run_draws`). `steps` is per evaluation trial; `seed` is the
    trials' base seed and the recordings' unless `recording_seed` is given; the training steps follow
    `training_steps` with `steps_growth` (0: the presets' steps for every count); `initial_areas` is the
    recorder's `--env.initial_areas`.
    `training_seeds` trains every model and count once per seed (default: the configs' own seed);
    `train_flags[model]` are lerobot-train flags added to that model's config (checked by
    `training_jobs.check_train_flags`); `constant_query` evaluates every TAIRNN run once more at every level
    with `--policy.query_position=constant`; each of `hide_tool_windows` evaluates every run (and with
    `constant_query` every TAIRNN run's constant query) once more under `paper` with the tool hidden over its
    steps."""
    train_flags = {m: tuple((train_flags or {}).get(m, ())) for m in demo.MODELS}
    recording_seed = seed if recording_seed is None else recording_seed
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    timer = demo.StageTimer(output_dir)
    config_seeds = {m: configured_seed(demo.train_config_path(m, config_dir)) for m in demo.MODELS}
    # A seed the config already sets keeps the plain folder names, so one-seed studies (and make demo's
    # runs) are reused when more seeds are asked for. Seed-major order: the side-by-side pairs are one seed.
    runs = [
        (m, None if s == config_seeds[m] else s)
        for s in dict.fromkeys(training_seeds or [None])
        for m in demo.MODELS
    ]
    rows, ablation_rows, hidden_rows = [], [], []
    train_steps = {}
    for n in demos:
        train_steps[n] = {
            m: study_training_steps(demo.train_config_path(m, config_dir), n, steps_growth)
            for m in demo.MODELS
        }
        reuse_demo = (
            demo_dir is not None
            and not force
            and any(s is None for _, s in runs)
            and demo_run_reusable(
                demo_dir, n, recording_seed, config_dir, train_steps[n], train_flags, initial_areas
            )
        )
        repo_id = f"local/forceps{n}"
        train_dirs = {(m, s): output_dir / "train" / f"{m}-{n}demos{seed_tag(s)}" for m, s in runs}
        if reuse_demo:
            log.info("reusing the demo run in %s for %d demonstrations", demo_dir, n)
            data_root = Path(demo_dir) / "data"
            train_dirs.update({(m, None): Path(demo_dir) / "train" / m for m in demo.MODELS})
        else:
            data_root = output_dir / "data" / f"forceps{n}"
            timer.run(
                f"record {n}",
                lambda r=data_root, n=n, rid=repo_id: demo.record_dataset(
                    r, n, recording_seed, force, rid, initial_areas
                ),
            )
        jobs = [
            TrainJob(
                m,
                data_root,
                train_dirs[m, s],
                demo.train_config_path(m, config_dir),
                repo_id,
                train_steps[n][m],
                s,
                train_flags[m],
            )
            for m, s in runs
            if not (reuse_demo and s is None)
        ]
        # (row, job) in the report's order; then, when asked, TAIRNN's runs again with a constant query, and
        # every run with the tool hidden
        evaluations, ablations, hidden = [], [], []
        queries = (None, "constant") if constant_query else (None,)
        evaluation_settings = [(q, lv, None) for q in queries for lv in levels]
        evaluation_settings += [(q, "paper", window) for window in hide_tool_windows for q in queries]
        for query, lv, hide in evaluation_settings:
            for m, s in runs:
                if query is not None and m != "tairnn":
                    continue
                job = EvalJob(
                    checkpoint_path(train_dirs[m, s]),
                    output_dir / evaluation_name(m, n, lv, s, query, hide),
                    lv,
                    trials_per_area,
                    seed,
                    steps,
                    batch_size=batch_size,
                    query_position=query,
                    tool_hidden=hide,
                )
                if reuse_demo and s is None:
                    if hide is not None:
                        demo_eval = demo.hidden_tool_dir_name(m, hide, query)
                    elif query:
                        demo_eval = demo.constant_query_dir_name(lv)
                    else:
                        demo_eval = demo.eval_dir_name(m, lv)
                    adopt_demo_evaluation(
                        Path(demo_dir) / demo_eval,
                        job.eval_dir,
                        job.checkpoint,
                        lv,
                        trials_per_area,
                        seed,
                        steps,
                        job.policy_overrides,
                        hide,
                    )
                row = {"model": m, "demos": n, "distractors": lv, "seed": config_seeds[m] if s is None else s}
                if hide is not None:
                    hidden.append(({**row, "query_position": query, "tool_hidden": hide}, job))
                else:
                    (ablations if query else evaluations).append((row, job))
        eval_jobs = [job for _, job in evaluations + ablations + hidden]
        # Each run's evaluations start as soon as it has trained, beside the runs still training.
        timer.run(
            f"train + eval {n}" if jobs else f"eval {n}",
            lambda ts=jobs, es=eval_jobs: demo.train_and_evaluate(ts, es, force),
        )
        rows += [{**row, "table": demo.load_json(job.eval_dir / "table1.json")} for row, job in evaluations]
        ablation_rows += [
            {**row, "table": demo.load_json(job.eval_dir / "table1.json")} for row, job in ablations
        ]
        hidden_rows += [{**row, "table": demo.load_json(job.eval_dir / "table1.json")} for row, job in hidden]
    settings = {
        "trials_per_area": trials_per_area,
        "seed": seed,
        "recording_seed": recording_seed,
        "steps": steps,
        "train_steps": train_steps,
        "train_flags": train_flags,
        "hide_tool_windows": tuple(hide_tool_windows),
        "initial_areas": initial_areas,
    }
    report = write_study_report(output_dir, rows, timer, settings, ablation_rows, hidden_rows)
    log.info("report: %s", report)
    if collect is not None:
        collect.extend(rows)
    return report


def draw_dir(output_dir: Path, recording_seed: int) -> Path:
    return Path(output_dir) / f"recording{recording_seed}"


def run_draws(
    output_dir: Path, *study_args: Any, recording_seeds: Sequence[int], **study_kwargs: Any
) -> Path:
    """The study once per recording seed, each in `<out>/recording<R>/` with its own report, then
    `<out>/report.md`: per count and level, each model's mean min distance and their difference per
    (recording seed, training seed), with the spread split into what the draw of the demonstrations brings,
    what the training seed brings, and the rest (`trial_stats.seed_grid_markdown`). `study_args` and
    `study_kwargs` are `run_study`'s after `output_dir`, less `recording_seed`."""
    output_dir = Path(output_dir)
    rows = []
    for seed in recording_seeds:
        draw_rows: list[dict] = []
        run_study(
            draw_dir(output_dir, seed), *study_args, recording_seed=seed, collect=draw_rows, **study_kwargs
        )
        rows += [{**r, "seeds": (seed, r["seed"])} for r in draw_rows]
    return write_draws_report(output_dir, rows, recording_seeds)


def write_draws_report(output_dir: Path, rows: list[dict], recording_seeds: Sequence[int]) -> Path:
    """`<out>/report.md` of `run_draws` from the rows of every draw (each with "seeds": (recording seed,
    training seed))."""
    lines = [
        "# SARNN vs TAIRNN over draws of the demonstrations and training seeds",
        "",
        f"Generated {dt.datetime.now().isoformat(timespec='seconds')} by `python -m lerobot_tairnn.study "
        "--recording_seeds`.",
        "",
        f"- Machine: {demo.machine_description()}",
        "- Recording seeds (each its own draw of the demonstrations, the same evaluation trials): "
        + ", ".join(f"[{s}]({draw_dir(Path('.'), s) / 'report.md'})" for s in recording_seeds)
        + f"; {seeds_text(rows)}.",
        "",
    ]
    levels = [lv for lv in demo.DISTRACTOR_LEVELS if any(r["distractors"] == lv for r in rows)]
    for n in sorted({r["demos"] for r in rows}):
        for lv in levels:
            group = [r for r in rows if r["demos"] == n and r["distractors"] == lv]
            lines += [
                f"## {n} demonstrations, `{lv}` disturbances",
                "",
                trial_stats.seed_grid_markdown(group),
                "",
            ]
    path = Path(output_dir) / "report.md"
    path.write_text("\n".join(lines))
    return path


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
    parser.add_argument(
        "--training_seeds",
        type=int,
        nargs="+",
        help="train every model and count once per training seed, and report the mean and SD over the "
        "runs (default: the configs' seed, one run per cell); e.g. 1000 2000 3000",
    )
    parser.add_argument(
        "--constant_query",
        action="store_true",
        help="also evaluate every TAIRNN run at every level with its queries reading a constant position "
        "(--policy.query_position=constant), and report the difference paired by trial",
    )
    parser.add_argument(
        "--recording_seeds",
        type=int,
        nargs="+",
        help="run the study once per recording seed (at least two), each in <output_dir>/recording<R>/, "
        "and report each model over the grid of recording and training seeds; e.g. 0 1 2 3",
    )
    demo.add_run_arguments(parser)
    args = parser.parse_args(argv)
    try:
        hide_tool_windows = demo.tool_hidden_windows(args)
        train_flags = demo.model_train_flags(args)
    except ValueError as err:
        parser.error(str(err))
    if args.recording_seeds is not None and len(set(args.recording_seeds)) < 2:
        parser.error("--recording_seeds needs two seeds or more (--recording_seed R records one draw)")
    if args.recording_seeds is not None and args.recording_seed is not None:
        parser.error("pass either --recording_seed or --recording_seeds, not both")
    demo.setup_logging()
    study_args = (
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
        args.training_seeds,
        train_flags,
        args.constant_query,
    )
    options = {"hide_tool_windows": hide_tool_windows, "initial_areas": args.initial_areas}
    if args.recording_seeds is None:
        report = run_study(*study_args, **options, recording_seed=args.recording_seed)
    else:
        report = run_draws(*study_args, **options, recording_seeds=list(dict.fromkeys(args.recording_seeds)))
    print(f"wrote {report}")


if __name__ == "__main__":
    main()
