"""`make demo`: record, train SARNN and TAIRNN, evaluate them as in the paper, draw figures, write a report.

    python -m lerobot_tairnn.demo [--output_dir outputs/demo] [--trials_per_area 10] [--force]
                                  [--tairnn_flag=--policy.<field>=<value>] [--sarnn_flag=...] [--train_flag=...]

Stages (each is reused when its output is already complete, unless --force):
    1. record   the default 15-episode dataset (lerobot-tairnn-record) -> <out>/data
                (a partial dataset is completed with --resume=true; --initial_areas cycle starts the
                episodes in areas I-V in turn instead of where each seed draws them; --recording_seed R
                draws other demonstrations than --seed, which the evaluation trials keep)
    2. train    SARNN and TAIRNN with the stock lerobot-train and configs/train_<model>_quick.json
                (plus any --<model>_flag and --train_flag, passed on to that model's lerobot-train),
       + eval   side by side with one core each -> <out>/train/<model>, output in <out>/train/<model>.log
                (a partial run resumes from its last checkpoint); then both models under distractors
                paper -> <out>/<model>/table1.json (with frames for the figures), and none / strong ->
                <out>/<model>-<distractors>/table1.json, lerobot-tairnn-eval side by side, one per core,
                output in <eval dir>/eval.log. A model's evaluations start as soon as its own training has
                finished, on the core it freed, while the other model still trains. TAIRNN is evaluated once
                more at every level with its queries reading a constant position instead of the tool's
                (--policy.query_position=constant) -> <out>/tairnn-constant-query[-<distractors>]/
                table1.json: how much its attention, and its robustness to the disturbances, owe to the
                robot's own position, the paper's idea. With --hide_tool_from_step N, SARNN, TAIRNN and
                TAIRNN with the constant query are evaluated once more under paper with the frames leaving
                the tool out from control step N on -> <out>/<model>-tool-hidden-<N>/,
                <out>/tairnn-constant-query-tool-hidden-<N>/: what each does when only the robot's own
                position says where the tool is. --hide_tool_windows 0 0-20 20 does so once per window
                (N-M: hidden over steps N to M - 1 only) -> <out>/<model>-tool-hidden-<N>[-<M>]/, and
                the report sets what each window costs each model side by side.
    4. figures  Figs. 5-8 and rollout videos -> <out>/figures/
    5. report   <out>/report.md: Table I beside the paper's numbers, success rates, figures, the
                disturbance comparison, the machine, the date and the wall time of every stage.

The library functions here (`record_dataset`, `train_and_evaluate`, `load_json`, ...) are shared with
`lerobot_tairnn.study`.
"""

import argparse
import datetime as dt
import json
import logging
import os
import platform
import shutil
import subprocess
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from lerobot_tairnn import trial_stats
from lerobot_tairnn.env_config import ToolHiddenWindow
from lerobot_tairnn.evaluation_jobs import EvalJob
from lerobot_tairnn.record import (
    INITIAL_AREA_MODES,
    recorded_env_setting,
    recorded_seed,
    simulation_mismatch,
)
from lerobot_tairnn.training_jobs import (
    TrainJob,
    check_train_flags,
    checkpoint_path,
    child_env,
    child_tmpdir,
    console_script,
    run_side_by_side,
)
from lerobot_tairnn.trial_stats import AREAS, PAPER_TABLE1

MODELS = ("sarnn", "tairnn")
DISTRACTOR_LEVELS = ("none", "paper", "strong")
# TAIRNN evaluated with its queries blind to the tool (`TAIRNNConfig.query_position`), under `paper`; the
# other levels add their name, as `eval_dir_name` does.
CONSTANT_QUERY_DIR = "tairnn-constant-query"
REPO_ROOT = Path(__file__).resolve().parent.parent
CONFIG_DIR = REPO_ROOT / "configs"
STAGES_FILE = "stages.json"
FIGURE_FILES = (
    "fig5_trajectories.png",
    "fig6_distance.png",
    "fig7_attention_points.png",
    "fig8_attention_maps.png",
)

log = logging.getLogger("lerobot_tairnn.demo")


# ---------------------------------------------------------------------------------------------- helpers


def run_command(cmd: Sequence[str]) -> None:
    """Run a command with its output (progress bars included) on this terminal; raise on failure."""
    log.info("$ %s", " ".join(cmd))
    scratch = child_tmpdir("command")
    try:
        result = subprocess.run(list(cmd), env=child_env(TMPDIR=scratch), check=False)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    if result.returncode != 0:
        raise RuntimeError(f"command failed with exit code {result.returncode}: {' '.join(cmd)}")


class StageTimer:
    """Wall time and status of each stage, kept in `<out>/stages.json` so a reused stage still reports the
    time it took when it ran.

    A stage returns "ran" (it did all its work), "reused" (none), or "completed" (it added what an earlier
    invocation had left undone: more episodes, an evaluation asked for since). A completed stage's time is
    added to the time recorded for it, so the report's total stays the time the pipeline took to make what
    the output folder holds."""

    def __init__(self, output_dir: Path):
        self.path = output_dir / STAGES_FILE
        self.stages: dict[str, dict] = json.loads(self.path.read_text()) if self.path.is_file() else {}
        self.ran: dict[str, str] = {}

    def adopt(self, name: str, was_named: Callable[[str], bool]) -> None:
        """Give stage `name`, when it has no entry yet, the summed times of the entries an earlier version
        recorded for the same work under other names (`was_named(old_name)`)."""
        old = [entry for key, entry in self.stages.items() if key != name and was_named(key)]
        if name in self.stages or not old:
            return
        self.stages[name] = {
            "wall_s": round(sum(entry.get("wall_s", 0.0) for entry in old), 1),
            "invocations": sum(entry.get("invocations", 1) for entry in old),
            "finished": max(entry.get("finished", "") for entry in old),
        }

    def run(self, name: str, fn: Callable[[], str]) -> str:
        """Run stage `fn` (returns "ran", "reused" or "completed") and record its wall time when it did work."""
        log.info("==> stage %s", name)
        start = time.perf_counter()
        status = fn()
        wall_s = time.perf_counter() - start
        self.ran[name] = status
        earlier = self.stages.get(name)
        if status == "completed" and earlier is not None:
            self.stages[name] = {
                "wall_s": round(earlier.get("wall_s", 0.0) + wall_s, 1),
                "invocations": earlier.get("invocations", 1) + 1,
                "finished": dt.datetime.now().isoformat(timespec="seconds"),
            }
        elif status != "reused" or earlier is None:
            self.stages[name] = {
                "wall_s": round(wall_s, 1),
                "finished": dt.datetime.now().isoformat(timespec="seconds"),
            }
        self.stages[name]["status"] = status
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text(json.dumps(self.stages, indent=2))
        log.info("<== stage %s %s in %.1f s", name, status, wall_s)
        return status


# ------------------------------------------------------------------------------------------- recording


def dataset_episodes(root: Path) -> int:
    """Episodes of the LeRobot dataset at `root` (0 when there is none)."""
    info = Path(root) / "meta" / "info.json"
    if not info.is_file():
        return 0
    return int(json.loads(info.read_text()).get("total_episodes", 0))


def record_dataset(
    root: Path,
    num_episodes: int,
    seed: int = 0,
    force: bool = False,
    repo_id: str | None = None,
    initial_areas: str = "random",
) -> str:
    """Record `num_episodes` expert demonstrations at `root` with the recorder's `--seed=seed` (`initial_areas`:
    its `--env.initial_areas`); complete a partial dataset, reuse a full one."""
    root = Path(root)
    if force and root.exists():
        shutil.rmtree(root)
    have = dataset_episodes(root)
    other = recording_mismatch(root, seed, initial_areas) if have else None
    if other:
        raise RuntimeError(
            f"The dataset at {root} was {other}. Pass another --output_dir, or delete it and the runs trained on "
            "it (or pass --force, which redoes every stage) to record it again."
        )
    if have >= num_episodes:
        mismatch = simulation_mismatch(root)
        if mismatch:
            raise RuntimeError(
                f"The dataset at {root} cannot be reused: {mismatch}. Delete it and the runs trained on it "
                "(or pass --force, which redoes every stage) to record it again."
            )
        log.info("dataset %s already holds %d episodes: reused", root, have)
        return "reused"
    cmd = [
        console_script("lerobot-tairnn-record"),
        f"--dataset.repo_id={repo_id or f'local/forceps{num_episodes}'}",
        f"--dataset.root={root}",
        f"--dataset.num_episodes={num_episodes}",
        f"--seed={seed}",
    ]
    if initial_areas != "random":
        cmd.append(f"--env.initial_areas={initial_areas}")
    if root.exists():
        cmd.append("--resume=true")
    run_command(cmd)
    return "completed" if have else "ran"


def recording_mismatch(root: Path, seed: int, initial_areas: str) -> str | None:
    """How the recording at `root` differs from one made with the recorder's `--seed=seed` and
    `--env.initial_areas=initial_areas` (None: it does not; a recording that does not say its seed is
    trusted). Neither pipeline reuses nor completes such a recording."""
    recorded_areas = recorded_env_setting(root, "initial_areas")
    if recorded_areas != initial_areas:
        return f"recorded with --initial_areas {recorded_areas}, not {initial_areas}"
    seed_before = recorded_seed(root)
    if seed_before is not None and seed_before != seed:
        return (
            f"recorded with --recording_seed {seed_before}, not {seed} (pass --recording_seed {seed_before} "
            "to use it)"
        )
    return None


def areas_text(initial_areas: str) -> str:
    """How the recording chose each episode's initial area, for the reports."""
    if initial_areas == "cycle":
        return "the episodes start in areas I-V in turn (`--initial_areas cycle`)"
    return "each episode's initial area drawn from its seed (`--initial_areas random`)"


# -------------------------------------------------------------------------------------------- training


def train_config_path(model: str, config_dir: Path | None = None) -> Path:
    """`configs/train_<model>_quick.json` (or the same name under `config_dir`)."""
    return Path(config_dir or CONFIG_DIR) / f"train_{model}_quick.json"


def model_train_flags(args: argparse.Namespace) -> dict[str, tuple[str, ...]]:
    """The lerobot-train flags of each model from `--train_flag` (both) and `--<model>_flag`, checked against
    that model's config (`check_train_flags`; a bad one is a usage error before anything runs)."""
    flags = {}
    for model in MODELS:
        given = [("--train_flag", f) for f in args.train_flag or []]
        given += [(f"--{model}_flag", f) for f in getattr(args, f"{model}_flag") or []]
        flags[model] = check_train_flags(train_config_path(model, args.config_dir), given)
    return flags


def tool_hidden_windows(args: argparse.Namespace) -> tuple[ToolHiddenWindow, ...]:
    """The windows of `--hide_tool_from_step N` (from N on) and `--hide_tool_windows`, each once, in order
    (a malformed one is a usage error before anything runs)."""
    given = (
        [] if args.hide_tool_from_step is None else [("--hide_tool_from_step", str(args.hide_tool_from_step))]
    )
    given += [("--hide_tool_windows", w) for w in args.hide_tool_windows or []]
    return tuple(dict.fromkeys(ToolHiddenWindow.parse(text, flag) for flag, text in given))


# ------------------------------------------------------------------------------ training + evaluation


def train_and_evaluate(
    train_jobs: Sequence[TrainJob], eval_jobs: Sequence[EvalJob], force: bool = False
) -> str:
    """Train every job and evaluate the checkpoints, side by side: the evaluations of a model whose training
    has finished start on the cores it freed while the other model still trains (see `run_side_by_side`); an
    evaluation of a checkpoint no job trains starts at once. "ran" (every job ran), "reused" (none) or
    "completed" (some: a rerun that adds evaluations to finished runs)."""
    trained_by = {checkpoint_path(job.train_dir): i for i, job in enumerate(train_jobs)}
    after = {
        len(train_jobs) + i: trained_by[Path(job.checkpoint)]
        for i, job in enumerate(eval_jobs)
        if Path(job.checkpoint) in trained_by
    }
    status = set(run_side_by_side([*train_jobs, *eval_jobs], force, after=after))
    if status == {"ran", "reused"}:
        return "completed"
    return "ran" if "ran" in status else "reused"


def eval_dir_name(model: str, distractors: str) -> str:
    """`<model>` for the paper's disturbance level, `<model>-<distractors>` for the others."""
    return model if distractors == "paper" else f"{model}-{distractors}"


def constant_query_dir_name(distractors: str) -> str:
    """Where TAIRNN's evaluation with a constant query under `distractors` goes."""
    return CONSTANT_QUERY_DIR if distractors == "paper" else f"{CONSTANT_QUERY_DIR}-{distractors}"


def hidden_tool_dir_name(model: str, window: ToolHiddenWindow, query_position: str | None = None) -> str:
    """Where an evaluation with the tool hidden over `window` goes (under `paper`): `<model>-tool-hidden-0`
    (from step 0 on), `<model>-tool-hidden-0-20` (steps 0-19)."""
    name = CONSTANT_QUERY_DIR if query_position == "constant" else model
    return f"{name}-tool-hidden-{window.tag}"


# The evaluations of each hidden-tool window: (model, query_position) and how the report names each.
HIDDEN_TOOL_RUNS = {
    ("sarnn", None): "SARNN",
    ("tairnn", None): "TAIRNN",
    ("tairnn", "constant"): "TAIRNN, constant query",
}


def load_json(path: Path) -> dict[str, Any]:
    return json.loads(Path(path).read_text())


# --------------------------------------------------------------------------------------------- report


def machine_description() -> str:
    """OS, CPU, core count and bfloat16 support, Python, torch and LeRobot versions of this machine."""
    import torch

    from lerobot_tairnn.predictive_rnn import cpu_has_native_bf16

    try:
        from importlib.metadata import version

        lerobot_version = version("lerobot")
    except Exception:  # noqa: BLE001
        lerobot_version = "?"
    cpu = platform.processor() or platform.machine()
    # Without them the quick preset's use_amp is switched off: the runs train in fp32, about 4x slower here.
    bf16 = "with" if cpu_has_native_bf16() else "without"
    return (
        f"{platform.platform()}; CPU {cpu}, {os.cpu_count()} logical cores, {bf16} bfloat16 instructions; "
        f"Python {platform.python_version()}, "
        f"torch {torch.__version__}, lerobot {lerobot_version}"
    )


def _fmt(stat: dict | tuple | None, digits: int) -> str:
    if stat is None:
        return "—"
    if isinstance(stat, tuple):
        return f"{stat[0]:.{digits}f} ± {stat[1]:.{digits}f}"
    return trial_stats.format_mean_sd(stat, digits)


def side_by_side_table1(tables: dict[str, dict]) -> str:
    """Table I with our SARNN/TAIRNN rows beside the paper's Conv./Prop. rows."""
    columns = [*AREAS, "Overall"]
    lines = ["| Model | Metric | " + " | ".join(columns) + " |", "|---|---|" + "---|" * len(columns)]
    for model in MODELS:
        table = tables.get(model)
        paper = PAPER_TABLE1[model]
        paper_name = "Conv." if model == "sarnn" else "Prop."
        for metric, digits in (("min_distance_mm", 2), ("steps_to_min", 1)):
            label = trial_stats.METRIC_LABELS[metric]
            if table is not None:
                stats = [table["areas"].get(a, {}).get(metric) for a in AREAS] + [table["overall"][metric]]
                lines.append(
                    f"| **{model.upper()} (this run)** | {label} | "
                    + " | ".join(_fmt(s, digits) for s in stats)
                    + " |"
                )
            paper_stats = [paper[metric][a] for a in AREAS] + [paper[metric]["overall"]]
            lines.append(
                f"| {paper_name} (paper) | {label} | "
                + " | ".join(_fmt(s, digits) for s in paper_stats)
                + " |"
            )
        if table is not None:
            rates = [table["areas"].get(a, {}).get("success_rate") for a in AREAS] + [
                table["overall"]["success_rate"]
            ]
            lines.append(
                f"| **{model.upper()} (this run)** | Success rate (< 10 mm) | "
                + " | ".join(trial_stats.format_rate(r) for r in rates)
                + " |"
            )
    return "\n".join(lines)


def disturbance_table(tables_by_level: dict[tuple[str, str], dict]) -> str:
    """Overall min distance, steps and success (and per-area success) per model and disturbance level."""
    lines = [
        "| Model | Distractors | Min distance [mm] | Steps to min | Success | "
        + " | ".join(f"Success {a}" for a in AREAS)
        + " |",
        "|---|---|---|---|---|" + "---|" * len(AREAS),
    ]
    for model in MODELS:
        for level in DISTRACTOR_LEVELS:
            t = tables_by_level.get((model, level))
            if t is None:
                continue
            o = t["overall"]
            lines.append(
                f"| {model.upper()} | {level} | {_fmt(o['min_distance_mm'], 2)} | "
                f"{_fmt(o['steps_to_min'], 1)} | "
                f"{trial_stats.format_rate(o['success_rate'])} | "
                + " | ".join(
                    trial_stats.format_rate(t["areas"].get(a, {}).get("success_rate")) for a in AREAS
                )
                + " |"
            )
    return "\n".join(lines)


def attention_table(tables: dict[str, dict]) -> str:
    """Per model: how far each attention point follows the scene across trials, and how many never do."""
    lines = [
        "| Model | Spread of each point across trials (fraction of the image) | Static points "
        "| Points following the sphere / the tool tip (R² >= 0.5) |",
        "|---|---|---|---|",
    ]
    for model in MODELS:
        spread = tables.get(model, {}).get("attention")
        if spread:
            count = len(spread["spread_across_trials"])
            follows = tables[model].get("attention_follows")
            followed = f"{follows['sphere_points']} / {follows['tool_points']}" if follows else "—"
            lines.append(
                f"| {model.upper()} | {trial_stats.format_spread(spread)} | {spread['static_points']} of {count} "
                f"| {followed} |"
            )
    return "\n".join(lines) if len(lines) > 2 else ""


def stage_table(stages: dict[str, dict], ran: dict[str, str]) -> str:
    """This invocation's stages (run, reused or completed) with the wall time each took when it ran, summed
    over the invocations that did its work (see `StageTimer`). Entries in stages.json from stages this version
    no longer has (an older version's per-evaluation stages, say) are left out, so the total is the time this
    pipeline takes."""
    lines = ["| Stage | This invocation | Wall time when it ran [s] |", "|---|---|---|"]
    total = 0.0
    for name, status in ran.items():
        stage = stages.get(name, {})
        wall_s = stage.get("wall_s", 0.0)
        total += wall_s
        parts = stage.get("invocations", 1)
        lines.append(f"| {name} | {status} | {wall_s:.1f}{f' ({parts} invocations)' if parts > 1 else ''} |")
    lines.append(f"| **total** | | **{total:.1f}** ({total / 60:.1f} min) |")
    return "\n".join(lines)


def summary_sentence(tables: dict[str, dict]) -> str:
    if not all(m in tables for m in MODELS):
        return ""
    s, t = tables["sarnn"]["overall"], tables["tairnn"]["overall"]
    dd = t["min_distance_mm"]["mean"] - s["min_distance_mm"]["mean"]
    ds = t["steps_to_min"]["mean"] - s["steps_to_min"]["mean"]
    return (
        f"Overall, TAIRNN's mean minimum distance is {abs(dd):.2f} mm {'lower' if dd < 0 else 'higher'} than "
        f"SARNN's ({t['min_distance_mm']['mean']:.2f} vs {s['min_distance_mm']['mean']:.2f} mm; "
        "paper: 13.00 vs "
        f"17.00 mm), it needs {abs(ds):.1f} {'fewer' if ds < 0 else 'more'} steps to reach it "
        f"({t['steps_to_min']['mean']:.1f} vs {s['steps_to_min']['mean']:.1f}; paper: 20.2 vs 31.8), and its "
        f"success rate is {trial_stats.format_rate(t['success_rate'])} "
        f"vs {trial_stats.format_rate(s['success_rate'])}."
        + (
            f" Paired by trial (the same initial conditions), TAIRNN minus SARNN is {trial_stats.format_paired(paired)}."
            if (paired := trial_stats.paired_by_trial(tables["sarnn"], tables["tairnn"]))
            else ""
        )
    )


def constant_query_section(by_level: dict[tuple[str, str], dict], constant: dict[str, dict]) -> list[str]:
    """The report's check of TAIRNN's mechanism: at each disturbance level, its evaluation beside the same
    checkpoint's with the queries reading a constant position (`constant[level]`), paired by trial."""
    levels = [lv for lv in DISTRACTOR_LEVELS if lv in constant and ("tairnn", lv) in by_level]
    if not levels:
        return []
    lines = [
        "## Does TAIRNN's attention use the tool's position?",
        "",
        "The same TAIRNN checkpoint, evaluated again on the same trials with its queries reading the centre of "
        "the data's positions whatever the tool does (`--policy.query_position=constant`), so that its "
        "attention sees the image alone. The paper credits these queries with keeping TAIRNN on the task "
        "under visual disturbances: if they do, the constant query loses most where the disturbances are "
        "strongest.",
        "",
        "| Distractors | Queries | Min. distance [mm] | Steps to min. | Success |",
        "|---|---|---|---|---|",
    ]
    paired_lines = []
    for level in levels:
        for label, table in (
            ("the tool's position (the paper)", by_level[("tairnn", level)]),
            ("constant", constant[level]),
        ):
            o = table["overall"]
            lines.append(
                f"| {level} | {label} | {_fmt(o['min_distance_mm'], 2)} | {_fmt(o['steps_to_min'], 1)} "
                f"| {trial_stats.format_rate(o['success_rate'])} |"
            )
        paired = trial_stats.paired_by_trial(by_level[("tairnn", level)], constant[level])
        if paired is not None:
            paired_lines.append(
                f"- `{level}`: {trial_stats.format_paired(paired)}; {paired['same']} of {paired['n']} trials "
                "within 0.01 mm of each other."
            )
    if paired_lines:
        lines += [
            "",
            "Constant minus the paper's query, paired by trial:",
            "",
            *paired_lines,
            "",
            "A difference within about two standard errors of zero means that where the queries think the tool "
            "is does not change where the policy takes it.",
        ]
    return [*lines, ""]


def hidden_tool_explanation(window: ToolHiddenWindow) -> str:
    """What hiding the tool over `window` does and why it tests TAIRNN's query (the demo's and study's
    reports)."""
    steps = (
        f"from control step {window.from_step} on"
        if window.until_step is None
        else f"over control steps {window.from_step}-{window.until_step - 1}, drawing it again from step "
        f"{window.until_step}"
    )
    return (
        f"the frames leaving the tool and its shadow out {steps} (`{' '.join(window.env_flags())}`), as when it "
        "leaves the endoscope's view; the state still reports its pose. The paper gives the tool leaving the view "
        "as why both models failed on its right-hand areas. While it is hidden nothing in the image says where "
        "the tool is, so an attention point can only follow it through TAIRNN's queries, which read its "
        "position; with the constant query nothing of the attention can."
    )


def hidden_tool_section(
    by_level: dict[tuple[str, str], dict],
    hidden: dict[tuple[str, str | None], dict],
    window: ToolHiddenWindow | None,
) -> list[str]:
    """The report's evaluations with the tool hidden over `window` (`hidden[(model, query_position)]`) beside
    each model's own under `paper`, with the differences paired by trial."""
    if window is None or not hidden:
        return []
    lines = [
        f"## With the tool hidden {window.phrase}",
        "",
        f"The same checkpoints on the same trials under `paper`, with {hidden_tool_explanation(window)}",
        "",
        "| Model | Tool | Min. distance [mm] | Steps to min. | Success | Success I-V "
        "| Points following the sphere / the tool |",
        "|---|---|---|---|---|---|---|",
    ]
    rows = [
        (label, "in view", by_level.get((model, "paper")))
        for (model, q), label in HIDDEN_TOOL_RUNS.items()
        if q is None
    ]
    rows += [(label, f"hidden {window.phrase}", hidden.get(key)) for key, label in HIDDEN_TOOL_RUNS.items()]
    for label, tool, table in rows:
        if table is None:
            continue
        o, follows = table["overall"], table.get("attention_follows")
        followed = f"{follows['sphere_points']} / {follows['tool_points']}" if follows else "—"
        per_area = [trial_stats.format_rate(table["areas"].get(a, {}).get("success_rate")) for a in AREAS]
        lines.append(
            f"| {label} | {tool} | {_fmt(o['min_distance_mm'], 2)} | {_fmt(o['steps_to_min'], 1)} "
            f"| {trial_stats.format_rate(o['success_rate'])} | {' / '.join(per_area)} | {followed} |"
        )
    pairs = [
        ("SARNN, hidden minus in view", by_level.get(("sarnn", "paper")), hidden.get(("sarnn", None))),
        ("TAIRNN, hidden minus in view", by_level.get(("tairnn", "paper")), hidden.get(("tairnn", None))),
        ("TAIRNN minus SARNN, both hidden", hidden.get(("sarnn", None)), hidden.get(("tairnn", None))),
        (
            "TAIRNN hidden, the constant query minus the paper's",
            hidden.get(("tairnn", None)),
            hidden.get(("tairnn", "constant")),
        ),
    ]
    paired_lines = [
        f"- {label}: {trial_stats.format_paired(paired)}."
        for label, first, second in pairs
        if first and second and (paired := trial_stats.paired_by_trial(first, second))
    ]
    if paired_lines:
        lines += ["", "Paired by trial (minimum distance):", "", *paired_lines]
    return [*lines, ""]


def write_report(output_dir: Path, timer: StageTimer, settings: dict[str, Any]) -> Path:
    """Write `<out>/report.md` from the saved evaluations, figures and stage times."""
    output_dir = Path(output_dir)
    tables, by_level, speeds = {}, {}, []
    for model in MODELS:
        for level in DISTRACTOR_LEVELS:
            d = output_dir / eval_dir_name(model, level)
            if (d / "table1.json").is_file():
                by_level[(model, level)] = load_json(d / "table1.json")
                if level == "paper":
                    tables[model] = by_level[(model, level)]
            if (d / "run_info.json").is_file():
                speeds.append(load_json(d / "run_info.json"))
    constant = {
        level: load_json(path)
        for level in DISTRACTOR_LEVELS
        if (path := output_dir / constant_query_dir_name(level) / "table1.json").is_file()
    }
    train_info, training_seeds = [], {}
    for model in MODELS:
        cfg_path = checkpoint_path(output_dir / "train" / model) / "train_config.json"
        if cfg_path.is_file():
            cfg = load_json(cfg_path)
            training_seeds[model] = cfg.get("seed")
            flags = settings.get("train_flags", {}).get(model)
            train_info.append(
                f"- {model.upper()}: {cfg.get('steps')} steps, batch size {cfg.get('batch_size')}, "
                f"checkpoint `{checkpoint_path(output_dir / 'train' / model).relative_to(output_dir)}`"
                + (f", lerobot-train flags beyond the config: `{' '.join(flags)}`" if flags else "")
            )
    windows = tuple(settings.get("hide_tool_windows", ()))

    def report_row(model: str, table: dict, **keys) -> dict:
        """An evaluation as a row of the study's report tables (this one run per model)."""
        run = {"demos": settings["num_episodes"], "distractors": "paper", "seed": training_seeds.get(model)}
        return run | keys | {"model": model, "table": table}

    hidden_sections, hidden_rows = [], []
    for window in windows:
        hidden = {}
        for model, query_position in HIDDEN_TOOL_RUNS:
            path = output_dir / hidden_tool_dir_name(model, window, query_position) / "table1.json"
            if path.is_file():
                hidden[(model, query_position)] = table = load_json(path)
                hidden_rows.append(
                    report_row(model, table, query_position=query_position, tool_hidden=window)
                )
        hidden_sections += hidden_tool_section(by_level, hidden, window)
    if len(windows) > 1:
        from lerobot_tairnn.study import hidden_window_sections  # the study imports this module

        in_view = [report_row(model, table) for model, table in tables.items()]
        ablation = [report_row("tairnn", constant["paper"])] if "paper" in constant else []
        hidden_sections += hidden_window_sections(in_view, ablation, hidden_rows, windows)
    n = settings["trials_per_area"]
    lines = [
        "# TAIRNN vs SARNN on the simulated forceps approach task",
        "",
        f"Generated {dt.datetime.now().isoformat(timespec='seconds')} by `python -m lerobot_tairnn.demo`.",
        "",
        f"- Machine: {machine_description()}",
        f"- Data: {settings['num_episodes']} scripted demonstrations recorded with distractors `paper` "
        f"(`{Path(settings['data_root']).name}/`), as the paper's 15 teleoperated trials; recording seed "
        f"{settings.get('recording_seed', settings['seed'])}, "
        f"{areas_text(settings.get('initial_areas', 'random'))}.",
        f"- Evaluation: 5 initial areas × {n} trials × {settings['steps']} steps, one inference per step, "
        f"base seed {settings['seed']} (both models face identical initial conditions trial for trial). "
        "The paper ran 3 trials per area on the real robot.",
        *train_info,
        "",
        "## Table I: performance on the approach task (mean ± SD), distractors `paper`",
        "",
        side_by_side_table1(tables),
        "",
        f"Ours: n = {n} trials per area (SD over trials, ddof = 1); paper: n = 3 on the real Saroa robot. "
        "Success: the tool tip came within 10 mm of the sphere centre at any step "
        "(not reported in the paper). "
        "Steps to minimum count from the start pose (0 = it never got closer than where it began).",
        "",
        summary_sentence(tables),
        "",
        "## Where the attention points look",
        "",
        attention_table(tables),
        "",
        "Spread: SD over the trials of each point's position at the first step (the spheres lie centimetres "
        f"apart). A point under {trial_stats.STATIC_POINT_SPREAD} is static: it sits on a fixed spot, often "
        "an image border, whatever the scene. A model whose points are all static acts the same in every "
        "area. Following the sphere: the sphere's image position explains at least half the variance of the "
        "point's first-step position across trials (before the tool moves); following the tool tip: the tip's "
        "motion explains at least half of the point's motion within trials (`attention_follows` in "
        "table1.json holds each point's R²).",
        "",
        *constant_query_section(by_level, constant),
        *hidden_sections,
        "## Figures (area II, first trial, the same initial state for both models)",
        "",
    ]
    captions = {
        "fig5_trajectories.png": "Fig. 5: tool-tip paths, SARNN blue, TAIRNN orange, 10 mm target sphere.",
        "fig6_distance.png": "Fig. 6: distance to target over steps, (a) SARNN, (b) TAIRNN; shaded: < 10 mm.",
        "fig7_attention_points.png": "Fig. 7: attention points (blue) on the camera frames over the trial.",
        "fig8_attention_maps.png": "Fig. 8: the raw attention maps (red high, blue low) per channel.",
    }
    for name, caption in captions.items():
        if (output_dir / "figures" / name).is_file():
            lines += [f"![{caption}](figures/{name})", "", f"*{caption}*", ""]
    videos = sorted((output_dir / "figures").glob("rollout_*")) if (output_dir / "figures").is_dir() else []
    if videos:
        lines += [
            "Rollout videos with attention points: "
            + ", ".join(f"[{v.name}](figures/{v.name})" for v in videos),
            "",
        ]
    lines += [
        "## Visual disturbances",
        "",
        "Both models trained once on `paper` data, evaluated under no, the paper's and stronger disturbances "
        f"({n} trials per area each).",
        "",
        disturbance_table(by_level),
        "",
        "## Evaluation speed",
        "",
        "| Run | Trials | Wall [s] | Trials/s |",
        "|---|---|---|---|",
        *[
            f"| {s['model']} / {s['distractors']} | {5 * s['trials_per_area']} | {s['wall_s']:.1f} "
            f"| {s['trials_per_s']:.2f} |"
            for s in speeds
        ],
        "",
        "## Stages",
        "",
        stage_table(timer.stages, timer.ran),
        "",
    ]
    path = output_dir / "report.md"
    path.write_text("\n".join(lines))
    return path


# ------------------------------------------------------------------------------------------- pipeline


def figures_complete(figures_dir: Path, eval_dirs: Sequence[Path]) -> bool:
    files = [figures_dir / f for f in FIGURE_FILES]
    if not all(f.is_file() for f in files):
        return False
    newest_eval = max((Path(d) / "table1.json").stat().st_mtime for d in eval_dirs)
    return min(f.stat().st_mtime for f in files) >= newest_eval


def draw_figures(output_dir: Path, force: bool = False) -> str:
    from lerobot_tairnn.figures import make_figures

    eval_dirs = {m: output_dir / eval_dir_name(m, "paper") for m in MODELS}
    if not force and figures_complete(output_dir / "figures", list(eval_dirs.values())):
        return "reused"
    make_figures(eval_dirs, output_dir / "figures")
    return "ran"


def run_demo(
    output_dir: Path,
    trials_per_area: int = 10,
    seed: int = 0,
    num_episodes: int = 15,
    steps: int = 100,
    batch_size: int = 5,
    force: bool = False,
    levels: Sequence[str] = DISTRACTOR_LEVELS,
    config_dir: Path | None = None,
    training_steps: int | None = None,
    train_flags: dict[str, Sequence[str]] | None = None,
    hide_tool_windows: Sequence[ToolHiddenWindow] = (),
    initial_areas: str = "random",
    recording_seed: int | None = None,
) -> Path:
    """The whole `make demo` pipeline; returns the report path. `seed` is the evaluation trials' base seed and
    the recording's unless `recording_seed` is given; `training_steps` overrides the quick configs' optimiser
    steps (None: what they set); `train_flags[model]` are lerobot-train flags added to that model's config
    (checked by `check_train_flags`); each of `hide_tool_windows` adds the evaluations with the tool hidden
    over its steps; `initial_areas` is the recorder's `--env.initial_areas`."""
    recording_seed = seed if recording_seed is None else recording_seed
    train_flags = {m: tuple((train_flags or {}).get(m, ())) for m in MODELS}
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    timer = StageTimer(output_dir)
    data_root = output_dir / "data"
    repo_id = f"local/forceps{num_episodes}"
    timer.run(
        "record",
        lambda: record_dataset(data_root, num_episodes, recording_seed, force, repo_id, initial_areas),
    )
    jobs = [
        TrainJob(
            m,
            data_root,
            output_dir / "train" / m,
            train_config_path(m, config_dir),
            repo_id,
            training_steps,
            extra_args=train_flags[m],
        )
        for m in MODELS
    ]
    levels = ("paper", *[lv for lv in levels if lv != "paper"])
    eval_jobs = [
        EvalJob(
            checkpoint_path(output_dir / "train" / model),
            output_dir / eval_dir_name(model, level),
            level,
            trials_per_area,
            seed,
            steps,
            save_frames=(level == "paper"),
            batch_size=batch_size,
        )
        for level in levels
        for model in MODELS
    ]
    eval_jobs += [
        EvalJob(
            checkpoint_path(output_dir / "train" / "tairnn"),
            output_dir / constant_query_dir_name(level),
            level,
            trials_per_area,
            seed,
            steps,
            batch_size=batch_size,
            query_position="constant",
        )
        for level in levels
    ]
    eval_jobs += [
        EvalJob(
            checkpoint_path(output_dir / "train" / model),
            output_dir / hidden_tool_dir_name(model, window, query_position),
            "paper",
            trials_per_area,
            seed,
            steps,
            save_frames=query_position is None,  # for lerobot-tairnn-figures on the hidden-tool trials
            batch_size=batch_size,
            query_position=query_position,
            tool_hidden=window,
        )
        for window in hide_tool_windows
        for model, query_position in HIDDEN_TOOL_RUNS
    ]
    # One name whatever is evaluated, so a rerun that adds evaluations adds its time to this stage's; before
    # 2026-12-24 the name listed the evaluations, one entry per set of them.
    stage = f"train {' + '.join(MODELS)}, evaluate"
    timer.adopt(stage, lambda old: old.startswith(f"train {' + '.join(MODELS)}, eval ("))
    timer.run(
        stage,
        lambda: train_and_evaluate(jobs, eval_jobs, force),
    )
    timer.run("figures", lambda: draw_figures(output_dir, force))
    settings = {
        "trials_per_area": trials_per_area,
        "seed": seed,
        "recording_seed": recording_seed,
        "num_episodes": num_episodes,
        "steps": steps,
        "data_root": str(data_root),
        "train_flags": train_flags,
        "hide_tool_windows": tuple(hide_tool_windows),
        "initial_areas": initial_areas,
    }
    report = write_report(output_dir, timer, settings)
    log.info("report: %s", report)
    return report


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags `make demo` and `make study` share: evaluation protocol, configs, levels, --force."""
    parser.add_argument(
        "--trials_per_area", type=int, default=10, help="evaluation trials per area (paper: 3)"
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        help="base seed of the evaluation trials, and of the recording unless --recording_seed is given",
    )
    parser.add_argument(
        "--recording_seed",
        type=int,
        default=None,
        help="the recorder's --seed, to draw other demonstrations while the trials stay the same "
        "(default: --seed); a recording is never reused with another",
    )
    parser.add_argument("--steps", type=int, default=100, help="control steps per evaluation trial")
    parser.add_argument("--batch_size", type=int, default=5, help="envs stepped together during evaluation")
    parser.add_argument(
        "--config_dir",
        type=Path,
        default=None,
        help="folder with train_sarnn_quick.json / train_tairnn_quick.json (default: configs/)",
    )
    parser.add_argument(
        "--levels",
        nargs="+",
        default=list(DISTRACTOR_LEVELS),
        choices=DISTRACTOR_LEVELS,
        help="disturbance levels to evaluate (paper is always evaluated)",
    )
    parser.add_argument(
        "--initial_areas",
        choices=INITIAL_AREA_MODES,
        default="random",
        help="where the recorded episodes start (the recorder's --env.initial_areas): random, drawn from each "
        "episode's seed (15 episodes: 5 / 5 / 1 / 2 / 2 in areas I-V), or cycle, areas I-V in turn",
    )
    parser.add_argument(
        "--hide_tool_from_step",
        type=int,
        default=None,
        metavar="N",
        help="also evaluate the models under paper with the frames leaving the tool out from control step N on "
        "(0: throughout), paired by trial in the report with their evaluations in view (SARNN, TAIRNN, and "
        "TAIRNN with the constant query where it is evaluated)",
    )
    parser.add_argument(
        "--hide_tool_windows",
        nargs="+",
        metavar="N[-M]",
        help="as --hide_tool_from_step, once per window: N hides the tool from step N on, N-M over steps N to "
        "M - 1 only (it comes back at M); e.g. 0 0-20 20",
    )
    parser.add_argument("--force", action="store_true", help="redo every stage even when its output exists")
    for name, whose in (("train_flag", "both models'"), *((f"{m}_flag", f"{m.upper()}'s") for m in MODELS)):
        parser.add_argument(
            f"--{name}",
            action="append",
            metavar="KEY=VALUE",
            help=f"a flag for {whose} lerobot-train on top of the config, e.g. "
            f"--{name}=--policy.future_pose_horizon=15 or --{name} policy.future_pose_horizon=15 "
            "(repeat for several)",
        )


def setup_logging() -> None:
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s", datefmt="%H:%M:%S", force=True
    )


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--output_dir", type=Path, default=Path("outputs/demo"))
    parser.add_argument("--num_episodes", type=int, default=15, help="demonstrations to record (paper: 15)")
    parser.add_argument(
        "--training_steps",
        type=int,
        default=None,
        help="optimiser steps of both trainings (default: the quick configs' steps); see the README's Speed "
        "section for what half of them costs on a CPU without bfloat16 instructions",
    )
    add_run_arguments(parser)
    args = parser.parse_args(argv)
    try:
        hide_tool_windows = tool_hidden_windows(args)
        train_flags = model_train_flags(args)
    except ValueError as err:
        parser.error(str(err))
    setup_logging()
    report = run_demo(
        args.output_dir,
        args.trials_per_area,
        args.seed,
        args.num_episodes,
        args.steps,
        args.batch_size,
        args.force,
        args.levels,
        args.config_dir,
        args.training_steps,
        train_flags,
        hide_tool_windows,
        args.initial_areas,
        args.recording_seed,
    )
    print(f"wrote {report}")


if __name__ == "__main__":
    main()
