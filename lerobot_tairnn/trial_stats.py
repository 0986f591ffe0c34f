"""Pure statistics of approach trials: per-trial metrics, Table I summaries and their Markdown layout.

No env, torch or files here: every function takes plain numbers, so the evaluator, the figures, the demo
report and the tests share one definition of each metric (paper Sec. III-E).

Conventions:
- A distance curve holds the tool-tip-to-sphere-centre distance in mm at every control step, index 0 being
  the state right after `reset()` and index t the state after the t-th action. "Steps to minimum distance"
  is therefore the index of the curve's minimum (0 when the policy never got closer than its start).
- SD is the sample standard deviation (ddof=1), as the paper reports for n=3; it is 0 for a single trial.
"""

import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

AREAS = ("I", "II", "III", "IV", "V")
SUCCESS_RADIUS_MM = 10.0

# The paper's Table I (mean, sd) per area and overall; "Conv." is SARNN, "Prop." is TAIRNN.
PAPER_TABLE1 = {
    "sarnn": {
        "min_distance_mm": {
            "I": (11.16, 1.23), "II": (14.92, 1.54), "III": (19.94, 2.15),
            "IV": (22.45, 2.51), "V": (16.55, 1.82), "overall": (17.00, 3.10),
        },
        "steps_to_min": {
            "I": (33.0, 3.0), "II": (35.0, 2.0), "III": (30.0, 4.0),
            "IV": (25.0, 2.0), "V": (36.0, 3.0), "overall": (31.8, 4.2),
        },
    },
    "tairnn": {
        "min_distance_mm": {
            "I": (10.00, 0.51), "II": (10.00, 0.62), "III": (16.75, 1.45),
            "IV": (18.24, 1.78), "V": (10.00, 0.73), "overall": (13.00, 2.50),
        },
        "steps_to_min": {
            "I": (21.0, 2.0), "II": (20.0, 1.0), "III": (20.0, 2.0),
            "IV": (20.0, 1.0), "V": (20.0, 2.0), "overall": (20.2, 0.9),
        },
    },
}  # fmt: skip

METRIC_LABELS = {
    "min_distance_mm": "Minimum Distance to Target [mm]",
    "steps_to_min": "Steps to Minimum Distance",
}


def trial_seed(seed: int, area_index: int, trial_index: int, n_areas: int = len(AREAS)) -> int:
    """The env seed of one trial, derived from the run's base seed only.

    It does not depend on the model, so SARNN and TAIRNN evaluated with the same `--seed` face identical
    initial conditions (sphere and tool start) trial for trial.
    """
    return seed * 100_000 + trial_index * n_areas + area_index


def trial_metrics(distance_mm: Sequence[float], success_radius_mm: float = SUCCESS_RADIUS_MM) -> dict:
    """Minimum distance, steps to reach it and success of one distance curve (see module conventions).

    Ties go to the earliest step: the minimum is *reached* the first time it occurs.
    """
    d = np.asarray(distance_mm, dtype=float)
    if d.ndim != 1 or d.size == 0:
        raise ValueError(f"distance_mm must be a non-empty 1-D curve, got shape {d.shape}")
    step = int(np.argmin(d))
    return {
        "min_distance_mm": float(d[step]),
        "steps_to_min": step,
        "success": bool(np.any(d <= success_radius_mm)),
    }


def mean_sd(values: Iterable[float]) -> dict[str, float]:
    """`{"mean": m, "sd": s}` with the sample SD (ddof=1), 0 for one value; NaNs for none."""
    v = np.asarray(list(values), dtype=float)
    if v.size == 0:
        return {"mean": float("nan"), "sd": float("nan")}
    sd = float(np.std(v, ddof=1)) if v.size > 1 else 0.0
    return {"mean": float(np.mean(v)), "sd": sd}


def mean_se(values: Iterable[float]) -> dict[str, float]:
    """`{"mean": m, "se": SD / sqrt(n)}` of paired differences; the SE is NaN for fewer than two."""
    v = list(values)
    stat = mean_sd(v)
    se = stat["sd"] / np.sqrt(len(v)) if len(v) > 1 else float("nan")
    return {"mean": stat["mean"], "se": float(se)}


def summarize_trials(trials: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Summary of a group of trials: mean/SD of min distance and steps to min, success rate and n."""
    return {
        "min_distance_mm": mean_sd(t["min_distance_mm"] for t in trials),
        "steps_to_min": mean_sd(t["steps_to_min"] for t in trials),
        "success_rate": float(np.mean([bool(t["success"]) for t in trials])) if trials else float("nan"),
        "n": len(trials),
    }


def summarize_by_area(
    trials: Sequence[Mapping[str, Any]], areas: Sequence[str] = AREAS
) -> tuple[dict[str, dict], dict]:
    """Per-area summaries (in `areas` order, areas without trials left out) and the overall summary.

    Overall pools all trials, as the paper's "Overall" column does (its SD is the SD over all 15 trials).
    """
    per_area = {}
    for area in areas:
        group = [t for t in trials if t["area"] == area]
        if group:
            per_area[area] = summarize_trials(group)
    return per_area, summarize_trials(trials)


# A point whose first-step position varies less than this (fraction of the image) across trials with
# spheres centimetres apart is not following the scene: it sits on a fixed spot (often an image border).
STATIC_POINT_SPREAD = 0.02


def attention_spread(trials: Sequence[Mapping[str, Any]]) -> dict[str, Any] | None:
    """How much each attention point follows the scene, from the trials' attention points.

    Returns {"spread_across_trials": [k values], "motion_in_trial": [k values], "static_points": n,
    "static_threshold": STATIC_POINT_SPREAD}, None when no trial recorded points. Spread: SD over trials of
    the point's position at the first step (mean of x and y, fraction of the image). Motion: SD over the
    steps of one trial, averaged over trials. A run whose points are all static cannot see where the sphere
    is, and acts the same in every area.
    """
    recorded = [np.asarray(t["attention_points"], dtype=float) for t in trials if t.get("attention_points")]
    if not recorded:
        return None
    first = np.stack([points[0] for points in recorded])  # (trials, k, 2)
    spread = first.std(axis=0).mean(axis=-1) if len(recorded) > 1 else np.zeros(first.shape[1])
    motion = np.mean([points.std(axis=0).mean(axis=-1) for points in recorded], axis=0)
    return {
        "spread_across_trials": np.round(spread, 4).tolist(),
        "motion_in_trial": np.round(motion, 4).tolist(),
        "static_points": int((spread < STATIC_POINT_SPREAD).sum()),
        "static_threshold": STATIC_POINT_SPREAD,
    }


# A point "follows" the sphere or the tool when a linear map of that object's image position explains at
# least this share of the variance of the point's position.
FOLLOWS_R2 = 0.5


def load_evaluation(eval_dir: str | Path) -> dict[str, Any]:
    """The `table1.json` dict of a lerobot-tairnn-eval output folder, for the scripts that read them: stops with
    a message naming the folder when it holds none."""
    path = Path(eval_dir) / "table1.json"
    if not path.is_file():
        raise SystemExit(f"{eval_dir} holds no table1.json: give folders lerobot-tairnn-eval wrote.")
    return json.loads(path.read_text())


def explained_variance(target: np.ndarray, regressor: np.ndarray) -> float:
    """R^2 of the least-squares affine fit of `target` (n, d) from `regressor` (n, m), pooled over d."""
    design = np.column_stack([regressor, np.ones(len(regressor))])
    coefficients, *_ = np.linalg.lstsq(design, target, rcond=None)
    residual = ((target - design @ coefficients) ** 2).sum()
    total = ((target - target.mean(axis=0)) ** 2).sum()
    return float(max(0.0, 1.0 - residual / total)) if total > 1e-12 else 0.0


def attention_follows(
    trials: Sequence[Mapping[str, Any]], steps: slice = slice(None)
) -> dict[str, Any] | None:
    """What each attention point follows, as shares of the variance of its position (R^2 of an affine fit).

    sphere_r2: at the first step, across trials, explained by the sphere's image position; the tool has not
    moved yet and its start does not depend on where the sphere is, so only a point that finds the sphere
    scores. A policy can only steer to the sphere through such a point.
    tool_r2: the point's motion within trials (each trial's mean removed), explained by the tool tip's; the
    sphere does not move during the approach, so it cannot explain that motion. `steps` limits it to those
    control steps (the whole rollout by default).

    Returns {"sphere_r2": [k], "tool_r2": [k], "sphere_points": n, "tool_points": m, "threshold": FOLLOWS_R2},
    None when fewer than two trials hold attention points and image positions.
    """
    usable = [
        t
        for t in trials
        if t.get("attention_points") and t.get("sphere_image_xy") and t.get("tool_tip_image_xy")
    ]
    if len(usable) < 2:
        return None
    first_points = np.stack(
        [np.asarray(t["attention_points"][0], dtype=float) for t in usable]
    )  # (trials, k, 2)
    spheres = np.stack([np.asarray(t["sphere_image_xy"], dtype=float) for t in usable])
    moves, tool_moves = [], []
    for t in usable:
        points = np.asarray(t["attention_points"], dtype=float)
        tool = np.asarray(t["tool_tip_image_xy"], dtype=float)[: len(points)]
        points, tool = points[: len(tool)][steps], tool[steps]
        moves.append(points - points.mean(axis=0))
        tool_moves.append(tool - tool.mean(axis=0))
    moves, tool_moves = np.concatenate(moves), np.concatenate(tool_moves)
    k = first_points.shape[1]
    sphere_r2 = [explained_variance(first_points[:, j], spheres) for j in range(k)]
    tool_r2 = [explained_variance(moves[:, j], tool_moves) for j in range(k)]
    return {
        "sphere_r2": np.round(sphere_r2, 3).tolist(),
        "tool_r2": np.round(tool_r2, 3).tolist(),
        "sphere_points": int(sum(r >= FOLLOWS_R2 for r in sphere_r2)),
        "tool_points": int(sum(r >= FOLLOWS_R2 for r in tool_r2)),
        "threshold": FOLLOWS_R2,
    }


def format_spread(spread: Mapping[str, Any]) -> str:
    """`"0.105, 0.147, ..."`: the attention points' spread across trials, as `attention_spread` gives it."""
    return ", ".join(f"{v:.3f}" for v in spread["spread_across_trials"])


def distance_by_unique_seed(runs: Sequence[Mapping[str, Any]]) -> dict[int, float]:
    """{seed: mean min distance} of the runs; a seed with two runs (other data, other settings) is left out,
    since it cannot say which of them to pair."""
    seeds = [run["seed"] for run in runs]
    return {
        run["seed"]: run["table"]["overall"]["min_distance_mm"]["mean"]
        for run in runs
        if run["seed"] is not None and seeds.count(run["seed"]) == 1
    }


def over_training_seeds(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Pool evaluations of runs trained with different seeds: each run counts once, by its overall mean.

    `runs`: [{"model": name, "seed": training seed or None, "table": a table1.json dict}, ...]. Returns
    {"models": {model: {"seeds": [...], "min_distance_mm": mean/SD over the runs, "steps_to_min": likewise,
    "success_rate": likewise, "runs": n}}, "difference": None or, for exactly two models, the second minus
    the first in min distance over the seeds both have: {"models": [a, b], "seeds": [...], "mean": d,
    "se": SD / sqrt(n) of the per-seed differences}}; a seed pairs only when each model has one run with it.
    """
    by_model: dict[str, list[Mapping[str, Any]]] = {}
    for run in runs:
        by_model.setdefault(run["model"], []).append(run)
    models = {}
    for model, group in sorted(by_model.items()):
        overall = [run["table"]["overall"] for run in group]
        models[model] = {
            "seeds": [run["seed"] for run in group],
            "min_distance_mm": mean_sd(o["min_distance_mm"]["mean"] for o in overall),
            "steps_to_min": mean_sd(o["steps_to_min"]["mean"] for o in overall),
            "success_rate": mean_sd(o["success_rate"] for o in overall),
            "runs": len(group),
        }
    difference = None
    if len(by_model) == 2:
        first, second = sorted(by_model)
        distance = {name: distance_by_unique_seed(by_model[name]) for name in (first, second)}
        seeds = sorted(distance[first].keys() & distance[second].keys())
        if seeds:
            stat = mean_se(distance[second][s] - distance[first][s] for s in seeds)
            difference = {"models": [first, second], "seeds": seeds, **stat}
    return {"models": models, "difference": difference}


def same_checkpoint(recorded: str | None, checkpoint: Path | str) -> bool:
    """Whether `recorded`, the checkpoint run_info.json names, is `checkpoint`. A local folder compares by its
    resolved path, since the evaluator records `--policy.path` as it was spelled: a rerun with an absolute
    `--output_dir` where the first run had a relative one would otherwise delete and redo every evaluation.
    A Hub id compares by its text."""
    if recorded is None:
        return False
    if recorded == str(checkpoint):
        return True
    recorded_path, checkpoint_path = Path(recorded), Path(checkpoint)
    return (
        recorded_path.exists()
        and checkpoint_path.exists()
        and recorded_path.resolve() == checkpoint_path.resolve()
    )


def differing_run(first: Mapping[str, Any], second: Mapping[str, Any]) -> str | None:
    """Why two evaluations' trials are not the same checkpoint's under the same disturbances, for the scripts
    that pair them: the setting that differs with both values, or None when nothing does. The checkpoints
    compare as `same_checkpoint` has them (a relative path is taken from the working directory)."""
    if first.get("checkpoint") != second.get("checkpoint") and not same_checkpoint(
        second.get("checkpoint"), first.get("checkpoint") or ""
    ):
        return (
            f"checkpoint: {first.get('checkpoint')} / {second.get('checkpoint')} "
            "(a relative path is taken from the working directory)"
        )
    if first.get("distractors") != second.get("distractors"):
        return f"distractors: {first.get('distractors')} / {second.get('distractors')}"
    return None


def paired_trials(first: Mapping[str, Any], second: Mapping[str, Any]) -> list[tuple[dict, dict]]:
    """The (first, second) trials of two evaluations that share a trial seed, in `first`'s order: two
    evaluations with the same base seed give their trials the same seeds, hence the same initial conditions."""
    by_seed = {t["seed"]: t for t in second["trials"]}
    return [(t, by_seed[t["seed"]]) for t in first["trials"] if t["seed"] in by_seed]


def paired_by_trial(first: Mapping[str, Any], second: Mapping[str, Any]) -> dict[str, Any] | None:
    """`second` minus `first` in minimum distance, trial by trial (`paired_trials`). Returns {"n", "mean",
    "se", "closer": trials where `second` came closer, "same": trials within 0.01 mm of each other}, or None
    when no trial pairs."""
    d = np.array([b["min_distance_mm"] - a["min_distance_mm"] for a, b in paired_trials(first, second)])
    if d.size == 0:
        return None
    return {
        "n": int(d.size),
        **mean_se(d),
        "closer": int((d < -0.01).sum()),
        "same": int((np.abs(d) <= 0.01).sum()),
    }


def format_paired(paired: Mapping[str, Any] | None) -> str:
    """`"-8.89 ± 2.30 mm (closer in 36 of 50)"`: `paired_by_trial`'s mean ± SE."""
    if paired is None:
        return "—"
    return f"{format_signed(paired['mean'])} ± {paired['se']:.2f} mm (closer in {paired['closer']} of {paired['n']})"


def complete_grid(cells: Mapping[tuple[Any, Any], float]) -> tuple[list, list]:
    """(rows, columns) of the largest rectangle of at least 2 x 2 in which every (row, column) has a value;
    ([], []) if there is none. Candidates are each row's columns and the columns two rows share."""
    columns_of: dict[Any, set] = {}
    for row, column in cells:
        columns_of.setdefault(row, set()).add(column)
    sets = list(columns_of.values())
    candidates = {frozenset(c) for c in sets} | {frozenset(a & b) for a in sets for b in sets}
    best: tuple[list, list] = ([], [])
    for columns in candidates:
        rows = [r for r, have in columns_of.items() if columns <= have]
        size = (len(rows) * len(columns), len(rows))  # the most cells, then the most rows
        if len(rows) >= 2 and len(columns) >= 2 and size > (len(best[0]) * len(best[1]), len(best[0])):
            best = (sorted(rows), sorted(columns))
    return best


def variance_components(cells: Mapping[tuple[Any, Any], float]) -> dict[str, Any] | None:
    """Split the spread of one value per (row, column), e.g. a run's mean min distance per (recording seed,
    training seed), into the part each factor brings, over the largest complete grid of the cells.

    The two-way random-effects model without replication, x = m + a_row + b_column + e, where e (the two
    factors' interaction, which one value per cell cannot tell from noise) takes what neither factor explains:
    from the mean squares MS_rows, MS_columns and MS_e, the variance of a is (MS_rows - MS_e) / columns, of b
    (MS_columns - MS_e) / rows, both floored at 0, and of e MS_e. The grand mean's SE counts all three, as a
    new draw of both factors would: sqrt(var_a / rows + var_b / columns + var_e / (rows * columns)).
    Returns {"rows", "columns", "mean", "se", "sd_rows", "sd_columns", "sd_residual"}; None without a
    complete 2 x 2 grid.
    """
    rows, columns = complete_grid(cells)
    if not rows:
        return None
    x = np.array([[cells[(r, c)] for c in columns] for r in rows], dtype=float)
    n_rows, n_columns = x.shape
    mean = float(x.mean())
    row_means, column_means = x.mean(axis=1), x.mean(axis=0)
    ms_rows = n_columns * float(np.sum((row_means - mean) ** 2)) / (n_rows - 1)
    ms_columns = n_rows * float(np.sum((column_means - mean) ** 2)) / (n_columns - 1)
    residual = x - row_means[:, None] - column_means[None, :] + mean
    ms_residual = float(np.sum(residual**2)) / ((n_rows - 1) * (n_columns - 1))
    var_rows = max(ms_rows - ms_residual, 0.0) / n_columns
    var_columns = max(ms_columns - ms_residual, 0.0) / n_rows
    se = np.sqrt(var_rows / n_rows + var_columns / n_columns + ms_residual / (n_rows * n_columns))
    return {
        "rows": rows,
        "columns": columns,
        "mean": mean,
        "se": float(se),
        "sd_rows": float(np.sqrt(var_rows)),
        "sd_columns": float(np.sqrt(var_columns)),
        "sd_residual": float(np.sqrt(ms_residual)),
    }


def grid_cell(value: float | None, signed: bool) -> str:
    if value is None:
        return "—"
    return format_signed(value) if signed else f"{value:.2f}"


def split_text(split: Mapping[str, Any], unit: str, digits: int, signed: bool = False) -> str:
    """`"mean 11.50 ± 0.50 mm (SE); SD from the recording seed 0.71, from the training seed 0.00, left over
    0.00 mm"` of a `variance_components` result (the mean with its sign for a difference)."""
    f = f".{digits}f"
    mean = format_signed(split["mean"]) if signed else f"{split['mean']:{f}}"
    return (
        f"mean {mean} ± {split['se']:{f}} {unit} (SE); SD from the recording seed "
        f"{split['sd_rows']:{f}}, from the training seed {split['sd_columns']:{f}}, left over "
        f"{split['sd_residual']:{f}} {unit}"
    )


def seed_grid_markdown(runs: Sequence[Mapping[str, Any]]) -> str:
    """Markdown: the mean min distance per (recording seed, training seed) for each model and, for two, their
    difference paired by both seeds; under each grid, the split of its spread over the largest complete grid
    (`variance_components`). `runs`: [{"model", "seeds": (recording seed, training seed), "table"}, ...]."""
    cells: dict[str, dict[tuple[int, int], float]] = {}
    success: dict[str, dict[tuple[int, int], float]] = {}
    keys = [(run["model"], run["seeds"]) for run in runs]
    # a seed not found, or two runs with the same seeds (other data or settings): no cell to put it in
    left_out = {(m, k) for m, k in keys if None in k or keys.count((m, k)) > 1}
    for run in runs:
        model, key = run["model"], run["seeds"]
        cells.setdefault(model, {})
        if (model, key) in left_out:
            continue
        cells[model][key] = run["table"]["overall"]["min_distance_mm"]["mean"]
        if "success_rate" in run["table"]["overall"]:
            success.setdefault(model, {})[key] = 100 * run["table"]["overall"]["success_rate"]
    models = sorted(cells)
    grids = {model: cells[model] for model in models}
    if len(models) == 2:
        first, second = models
        both = cells[first].keys() & cells[second].keys()
        grids[f"{second} - {first}"] = {k: cells[second][k] - cells[first][k] for k in both}
    lines = []
    for name, grid in grids.items():
        recordings = sorted({r for r, _ in grid})
        trainings = sorted({t for _, t in grid})
        lines += [
            f"{name.upper()}, mean min. distance [mm] per recording seed (rows) and training seed (columns):",
            "",
            "| Recording seed | " + " | ".join(map(str, trainings)) + " |",
            "|---|" + "---|" * len(trainings),
        ]
        signed = " - " in name
        for r in recordings:
            row = [grid_cell(grid.get((r, t)), signed) for t in trainings]
            lines.append(f"| {r} | " + " | ".join(row) + " |")
        split = variance_components(grid)
        if split is None:
            lines += ["", "(no complete grid of two recording seeds by two training seeds to split)", ""]
            continue
        lines += [
            "",
            f"Over recording seeds {' / '.join(map(str, split['rows']))} x training seeds "
            f"{' / '.join(map(str, split['columns']))}: {split_text(split, 'mm', 2, signed)}",
        ]
        rates = success.get(name, {})
        rates_split = variance_components({k: rates[k] for k in grid if k in rates})
        if rates_split is not None and (rates_split["rows"], rates_split["columns"]) == (
            split["rows"],
            split["columns"],
        ):
            lines.append(f"Success over the same grid: {split_text(rates_split, '%', 1)}")
        lines.append("")
    if left_out:
        lines.append(
            "Left out (a seed not found, or a second run with the same seeds): "
            + ", ".join(sorted(f"{m} {k}" for m, k in left_out))
        )
    return "\n".join(lines).rstrip()


def format_mean_sd(stat: Mapping[str, float], digits: int) -> str:
    """`"11.16 ± 1.23"`; an em dash for a missing value."""
    if stat is None or not np.isfinite(stat.get("mean", float("nan"))):
        return "—"
    return f"{stat['mean']:.{digits}f} ± {stat['sd']:.{digits}f}"


def format_rate_mean_sd(stat: Mapping[str, float]) -> str:
    """`"41.6 ± 11.4 %"`: a success rate's mean ± SD over runs, in percent."""
    return f"{100 * stat['mean']:.1f} ± {100 * stat['sd']:.1f} %"


def format_signed(value: float) -> str:
    """`"+2.17"`, and `"+0.00"` for a difference that rounds to zero from below (Python prints `"-0.00"`)."""
    return f"{round(value, 2) + 0.0:+.2f}"


def format_difference(difference: Mapping[str, Any]) -> str:
    """`"+2.17 ± 2.55"`: `over_training_seeds`' paired difference, mean ± SE (no SE from a single seed)."""
    spread = f" ± {difference['se']:.2f}" if np.isfinite(difference["se"]) else ""
    return f"{format_signed(difference['mean'])}{spread}"


def format_rate(rate: float | None) -> str:
    """`"80 %"`; an em dash for a missing value."""
    if rate is None or not np.isfinite(rate):
        return "—"
    return f"{100 * rate:.0f} %"


def tool_hidden_phrase(table: Mapping[str, Any]) -> str:
    """ ", tool hidden from step N" (", ... until step M" when it came back) for an evaluation whose frames
    left the tool out, else ""."""
    step, until = table.get("hide_tool_from_step"), table.get("hide_tool_until_step")
    if step is None:
        return ""
    return f", tool hidden from step {step}" + ("" if until is None else f" until step {until}")


def table1_markdown(table: Mapping[str, Any], title: str | None = None) -> str:
    """The paper's Table I layout for one model: metric rows, columns I..V and Overall, plus success rate.

    `table` is the dict written to `table1.json` (keys "model", "areas", "overall", ...).
    """
    areas = [a for a in AREAS if a in table["areas"]]
    columns = [*areas, "Overall"]
    stats = [table["areas"][a] for a in areas] + [table["overall"]]
    lines = []
    if title is None:
        title = (
            f"Performance on the approach task, {table.get('model', '?').upper()}, "
            f"distractors `{table.get('distractors', '?')}`{tool_hidden_phrase(table)} (mean ± SD)"
        )
    lines += [f"**{title}**", ""]
    lines.append("| Metric | " + " | ".join(columns) + " |")
    lines.append("|---|" + "---|" * len(columns))
    lines.append(
        f"| {METRIC_LABELS['min_distance_mm']} | "
        + " | ".join(format_mean_sd(s["min_distance_mm"], 2) for s in stats)
        + " |"
    )
    lines.append(
        f"| {METRIC_LABELS['steps_to_min']} | "
        + " | ".join(format_mean_sd(s["steps_to_min"], 1) for s in stats)
        + " |"
    )
    lines.append(
        "| Success rate (< 10 mm at any step) | "
        + " | ".join(format_rate(s["success_rate"]) for s in stats)
        + " |"
    )
    ns = sorted({s["n"] for s in stats[:-1]})
    n_text = "/".join(str(n) for n in ns)
    lines += [
        "",
        f"Note: values are mean ± sample SD over n={n_text} trials per area "
        f"({table['overall']['n']} overall).",
    ]
    spread = table.get("attention")
    if spread:
        lines.append(
            "Attention points, spread across trials at the first step (fraction of the image): "
            f"{format_spread(spread)}; "
            f"{spread['static_points']} of {len(spread['spread_across_trials'])} static "
            f"(< {spread['static_threshold']})."
        )
    follows = table.get("attention_follows")
    if follows:
        lines.append(
            f"Points that follow the sphere (R² >= {follows['threshold']}): {follows['sphere_points']} "
            f"(R² {', '.join(f'{v:.2f}' for v in follows['sphere_r2'])}); the tool tip: {follows['tool_points']} "
            f"(R² {', '.join(f'{v:.2f}' for v in follows['tool_r2'])})."
        )
    return "\n".join(lines) + "\n"
