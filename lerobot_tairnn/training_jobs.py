"""Training runs of `make demo` and `make study`: the stock lerobot-train, several at once.

On the 2-core CPU this project targets, one lerobot-train does not keep both cores busy (small convolutions
scale poorly across threads, and video decoding waits on compute), so two models trained side by side with
one thread each finish the pair sooner than one after the other: 12.0-12.9 min in `make demo` against 8.5-9.3 min
for each run alone (benchmarks/bench_parallel_training.py measures the compute part alone). `run_training_jobs`
starts every unfinished run, gives each an equal share of the cores, writes each run's output to
`<train_dir>.log`, notes which recording of the dataset it trains on in `<train_dir>.dataset.json`, and shows
one progress bar per run, read from those logs. The runner itself, `run_side_by_side`, also runs the
evaluations (`evaluation_jobs`).
"""

import contextlib
import copy
import functools
import hashlib
import io
import json
import logging
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

log = logging.getLogger("lerobot_tairnn.training_jobs")

# lerobot-train's progress bar prints "  123/1500 [" on every update.
PROGRESS_PATTERN = re.compile(rb"(\d+)/(\d+) \[")


def console_script(name: str) -> str:
    """Path of a console script of this environment (beside the running python), else from PATH."""
    beside = Path(sys.executable).parent / name
    if beside.is_file():
        return str(beside)
    found = shutil.which(name)
    if found is None:
        raise FileNotFoundError(f"{name} not found; install the project (pip install -e .) in this env")
    return found


def checkpoint_path(train_dir: Path) -> Path:
    """The final checkpoint folder lerobot-train writes (`checkpoints/last/pretrained_model`)."""
    return Path(train_dir) / "checkpoints" / "last" / "pretrained_model"


def configured_steps(config_path: Path) -> int | None:
    """Training steps set in a train config json (None when it leaves LeRobot's default)."""
    steps = json.loads(Path(config_path).read_text()).get("steps")
    return int(steps) if steps is not None else None


def configured_seed(config_path: Path) -> int:
    """The training seed a train config json gives lerobot-train (LeRobot's default when it sets none)."""
    return int(resolved_train_config(config_path)["seed"])


def last_checkpoint_step(train_dir: Path) -> int | None:
    """Step of the `last` checkpoint of a training run, None when it has none."""
    last = Path(train_dir) / "checkpoints" / "last"
    if not (last / "pretrained_model" / "config.json").is_file():
        return None
    try:
        return int(last.resolve().name)
    except ValueError:
        steps = json.loads((last / "pretrained_model" / "train_config.json").read_text()).get("steps")
        return int(steps) if steps is not None else None


def training_complete(train_dir: Path, config_path: Path, steps: int | None = None) -> bool:
    """Whether the run at `train_dir` reached `steps` (default: the number the config sets)."""
    step = last_checkpoint_step(train_dir)
    if step is None:
        return False
    wanted = steps if steps is not None else configured_steps(config_path)
    if wanted is None:
        wanted = json.loads((checkpoint_path(train_dir) / "train_config.json").read_text()).get("steps", step)
    return step >= int(wanted)


# Settings of a train config that TrainJob or lerobot-train itself sets (dataset location, output folder,
# resumption).
JOB_KEYS = ("dataset", "output_dir", "resume")
# Settings a config may leave unset (null) that lerobot-train fills in: the optimiser and scheduler from the
# policy's presets, TAIRNN's camera pose from the dataset the recorder wrote.
FILLED_AT_TRAINING = ("optimizer", "scheduler", "policy.camera_pose")


def resolved_train_config(config_path: Path, args: Sequence[str] = ()) -> dict:
    """A train config json with lerobot-train flags `args` applied and LeRobot's and the policy's defaults
    filled in, as plain JSON values."""
    # Keyed on the file's text, so an edited config is parsed afresh.
    text = Path(config_path).read_text()
    return copy.deepcopy(_resolved_train_config(str(Path(config_path).resolve()), text, tuple(args)))


# draccus builds lerobot-train's whole argument parser for every parse, reading the help of every field of
# every registered policy from its source: 2-3 s on a slow CPU, and a pipeline resolves the same configs
# several times (the seeds, each run's reuse check).
@functools.lru_cache(maxsize=64)
def _resolved_train_config(config_path: str, text: str, args: tuple[str, ...]) -> dict:
    import draccus
    from lerobot.configs.train import TrainPipelineConfig

    import lerobot_tairnn  # noqa: F401  (registers the policy types the config names)

    return draccus.encode(draccus.parse(TrainPipelineConfig, config_path=config_path, args=list(args)))


# lerobot-train flags the pipelines set themselves, with what to use instead.
PIPELINE_OWNED_FLAGS = {
    "--steps": "the pipeline's --training_steps (make demo) or --steps_growth (make study)",
    "--seed": "the config's seed, or --training_seeds (make study)",
    "--output_dir": "the pipeline's --output_dir",
    "--dataset": "the pipeline's --num_episodes (make demo) or --demos (make study)",
    "--resume": "nothing: an interrupted run resumes by itself",
    "--config_path": "the pipeline's --config_dir",
    "--policy.type": "another model's flag (--sarnn_flag or --tairnn_flag)",
}


def check_train_flags(config_path: Path, given: Sequence[tuple[str, str]]) -> tuple[str, ...]:
    """The lerobot-train flags of `given`, (pipeline option, flag) pairs such as ("--tairnn_flag",
    "--policy.point_temperature=0.01"), with a leading `--` added where missing, after checking that
    lerobot-train accepts them on top of `config_path`.

    Raises ValueError naming the option, the flag and the fix for a setting the pipeline sets itself, a flag
    without a value, a flag lerobot-train does not know, or a value it cannot parse."""
    flags = []
    for option, flag in given:
        flag = flag if flag.startswith("--") else f"--{flag}"
        name = flag.split("=", 1)[0]
        for owned, instead in PIPELINE_OWNED_FLAGS.items():
            if name == owned or name.startswith(owned + "."):
                raise ValueError(f"{option}={flag}: the pipeline sets {owned} itself; use {instead}")
        if "=" not in flag:
            raise ValueError(f"{option}={flag}: give the value as {option}={name}=<value>")
        flags.append(flag)
    if not flags:
        return ()
    shown = " ".join(f"{option}={flag}" for (option, _), flag in zip(given, flags, strict=True))
    usage = io.StringIO()
    try:
        # draccus reports an unknown flag through argparse: a usage screen on stderr and SystemExit.
        with contextlib.redirect_stderr(usage):
            resolved_train_config(config_path, flags)
    except SystemExit:
        reason = usage.getvalue().strip().splitlines()[-1].split("error: ", 1)[-1]
        raise ValueError(
            f"lerobot-train rejects {shown} on top of {config_path}: {reason} (`lerobot-train --help` "
            "lists its flags)"
        ) from None
    except Exception as err:  # draccus' DecodingError: a value of the wrong type
        reason = " ".join(str(err).split())
        raise ValueError(f"lerobot-train cannot parse {shown} on top of {config_path}: {reason}") from None
    return tuple(flags)


def config_differences(
    wanted: dict, saved: dict, prefix: str = "", defaults: dict | None = None
) -> list[str]:
    """`key: saved -> wanted` for every setting the run's saved train_config.json holds with another value.

    Settings `wanted` leaves unset that lerobot-train fills in (FILLED_AT_TRAINING) are not compared. A
    setting the run does not know (it was trained by an older version) is compared with its default in
    `defaults`, what the older version did: only a value other than that default counts as a change.
    """
    differences = []
    for key, value in wanted.items():
        name = f"{prefix}{key}"
        if (not prefix and key in JOB_KEYS) or (value is None and name in FILLED_AT_TRAINING):
            continue
        default = (defaults or {}).get(key)
        if key not in saved:
            if defaults and key in defaults and value != default:
                differences.append(
                    f"{name}: (unknown to the run, so {json.dumps(default)}) -> {json.dumps(value)}"
                )
            continue
        old = saved[key]
        if isinstance(value, dict) and isinstance(old, dict):
            nested = default if isinstance(default, dict) else None
            differences += config_differences(value, old, f"{name}.", nested)
        elif old != value:
            differences.append(f"{name}: {json.dumps(old)} -> {json.dumps(value)}")
    return differences


def policy_defaults(policy_type: str) -> dict:
    """The default settings of a policy type, as plain JSON values."""
    import draccus
    from lerobot.configs import PreTrainedConfig

    import lerobot_tairnn  # noqa: F401  (registers the policy types)

    # device set: left None, the config probes for an accelerator and warns that none is there.
    return draccus.encode(PreTrainedConfig.get_choice_class(policy_type)(device="cpu"))


# A dataset's meta files change whenever its episodes do: info.json holds the counts, stats.json the feature
# statistics (any new frame moves them), camera_info.json the recorder's seed and the scene's hash.
FINGERPRINT_FILES = ("info.json", "stats.json", "camera_info.json")


def dataset_fingerprint(root: Path) -> str | None:
    """sha256 over the dataset's meta files (FINGERPRINT_FILES); None when `root` holds no dataset."""
    meta = Path(root) / "meta"
    if not (meta / "info.json").is_file():
        return None
    digest = hashlib.sha256()
    for name in FINGERPRINT_FILES:
        path = meta / name
        digest.update(name.encode() + b"\0" + (path.read_bytes() if path.is_file() else b"") + b"\0")
    return digest.hexdigest()


def trained_on_path(train_dir: Path) -> Path:
    """Where a run notes the dataset it was started on (beside the run: lerobot-train owns `train_dir`)."""
    return Path(f"{train_dir}.dataset.json")


def dataset_change(train_dir: Path, data_root: Path) -> str | None:
    """Why the run at `train_dir` no longer matches the dataset at `data_root` (None when it does, when it has
    no checkpoint, or when it predates `<train_dir>.dataset.json`: that is logged and the run is trusted)."""
    if last_checkpoint_step(train_dir) is None:
        return None
    note = trained_on_path(train_dir)
    if not note.is_file():
        log.warning(
            "%s does not say which recording of %s it was trained on: reused as it is", train_dir, data_root
        )
        return None
    trained_on = json.loads(note.read_text())
    now = dataset_fingerprint(data_root)
    if trained_on.get("fingerprint") == now:
        return None
    if now is None:
        return f"the dataset it was trained on is no longer at {data_root}"
    return f"the dataset at {data_root} was recorded again after the run started"


def changed_settings(
    train_dir: Path,
    config_path: Path,
    steps: int | None = None,
    seed: int | None = None,
    extra_args: Sequence[str] = (),
) -> list[str]:
    """What `config_path` with the lerobot-train flags `extra_args` (and `steps` and `seed` in place of its
    own, when given) now sets differently from what the run at `train_dir` was trained with (empty when it has
    no checkpoint yet)."""
    if last_checkpoint_step(train_dir) is None:
        return []
    saved = json.loads((checkpoint_path(train_dir) / "train_config.json").read_text())
    wanted = resolved_train_config(config_path, extra_args)
    if steps is not None:
        wanted["steps"] = steps
    if seed is not None:
        wanted["seed"] = seed
    policy_type = wanted.get("policy", {}).get("type")
    defaults = {"policy": policy_defaults(policy_type)} if policy_type else None
    return config_differences(wanted, saved, defaults=defaults)


@dataclass
class TrainJob:
    """One lerobot-train run: `model` trained on the dataset at `data_root` into `train_dir`, for `steps`
    optimiser steps with training seed `seed` (None: what the config sets), with the lerobot-train flags
    `extra_args` on top of the config (`check_train_flags` checks them)."""

    label = "training"  # how `run_side_by_side` names the run and counts its progress
    unit = "step"

    model: str
    data_root: Path
    train_dir: Path
    config_path: Path
    repo_id: str
    steps: int | None = None
    seed: int | None = None
    extra_args: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        """The model, and the seed when the job sets one: several seeds of a model can run in one batch."""
        return self.model if self.seed is None else f"{self.model} seed {self.seed}"

    @property
    def log_path(self) -> Path:
        return Path(f"{self.train_dir}.log")

    def finished(self) -> bool:
        """Whether the run at `train_dir` reached its steps."""
        return training_complete(self.train_dir, self.config_path, self.steps)

    @property
    def settings_source(self) -> str:
        flags = [f"--{k}={v}" for k, v in (("steps", self.steps), ("seed", self.seed)) if v is not None]
        flags += self.extra_args
        return f"{self.config_path}" + (f" with {' '.join(flags)}" if flags else "")

    def reuse_problem(self) -> str | None:
        """Why the run already at `train_dir` must not be reused or resumed, with the fix (None when it may,
        or when there is none): other settings than the config (with `steps`, `seed` and `extra_args`) asks for, or another recording of
        the data."""
        train_dir = Path(self.train_dir)
        differences = changed_settings(train_dir, self.config_path, self.steps, self.seed, self.extra_args)
        if differences:
            return (
                f"{train_dir} was trained with other settings than {self.settings_source} asks for ("
                + "; ".join(differences)
                + f"). Delete {train_dir} to train {self.model} again with the new settings (or pass "
                "--force, which redoes every stage), or restore the config and flags to reuse the run."
            )
        changed = dataset_change(train_dir, self.data_root)
        if changed:
            return (
                f"{train_dir} cannot be reused: {changed}. Delete {train_dir} to train {self.model} on the "
                "dataset as it is now (or pass --force, which redoes every stage)."
            )
        return None

    def command(self, force: bool = False) -> list[str] | None:
        """The lerobot-train command still needed (a resume for a partial run), None when it is done."""
        train_dir = Path(self.train_dir)
        if not Path(self.config_path).is_file():
            raise FileNotFoundError(f"train config {self.config_path} not found")
        if force and train_dir.exists():
            shutil.rmtree(train_dir)
        problem = self.reuse_problem()
        if problem:
            raise ValueError(problem)
        if self.finished():
            log.info("%s already trained at %s: reused", self.name, checkpoint_path(train_dir))
            return None
        if last_checkpoint_step(train_dir) is not None:
            resume_config = checkpoint_path(train_dir) / "train_config.json"
            log.info("resuming %s from %s", self.name, resume_config)
            return [console_script("lerobot-train"), f"--config_path={resume_config}", "--resume=true"]
        if train_dir.exists():  # a run killed before its first checkpoint: start over
            shutil.rmtree(train_dir)
        train_dir.parent.mkdir(parents=True, exist_ok=True)
        trained_on_path(train_dir).write_text(
            json.dumps(
                {"dataset_root": str(self.data_root), "fingerprint": dataset_fingerprint(self.data_root)}
            )
        )
        return [
            console_script("lerobot-train"),
            f"--config_path={self.config_path}",
            f"--dataset.repo_id={self.repo_id}",
            f"--dataset.root={self.data_root}",
            f"--output_dir={train_dir}",
            *([f"--steps={self.steps}"] if self.steps is not None else []),
            *([f"--seed={self.seed}"] if self.seed is not None else []),
            *self.extra_args,
        ]


def child_env(**extra: str) -> dict[str, str]:
    """Environment of the commands these pipelines start: this one, MuJoCo on EGL unless set, plus `extra`."""
    return {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), **extra}


def child_tmpdir(label: str) -> str:
    """A fresh folder for a child command's TMPDIR; remove it with `shutil.rmtree` once the command ends.

    LeRobot 0.6.1 copies a saved policy config to a temporary JSON file that it never deletes
    (`delete=False` in `PreTrainedConfig.from_pretrained`), once per evaluation and per resumed training
    run: without this, every `make demo` and `make study` left such copies in /tmp."""
    return tempfile.mkdtemp(prefix=f"lerobot-tairnn-{label}-")


def cores() -> int:
    """CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def read_progress(log_path: Path) -> tuple[int, int] | None:
    """(step, total) of the last progress-bar update in a lerobot-train log, None before the first."""
    try:
        with open(log_path, "rb") as f:
            f.seek(max(0, f.seek(0, os.SEEK_END) - 4096))
            matches = PROGRESS_PATTERN.findall(f.read())
    except FileNotFoundError:
        return None
    return (int(matches[-1][0]), int(matches[-1][1])) if matches else None


def log_tail(log_path: Path, lines: int = 15) -> str:
    """The last `lines` non-empty lines of a log (progress-bar redraws count as lines)."""
    text = Path(log_path).read_bytes().decode(errors="replace").replace("\r", "\n")
    return "\n".join([line for line in text.splitlines() if line.strip()][-lines:])


def wait_for_any_exit(processes: Sequence[subprocess.Popen], seconds: float) -> None:
    """Sleep `seconds` (the progress bars' refresh) or until one of `processes` exits, whichever comes first:
    the run waiting for a core, or for that run's end, starts at once."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and all(process.poll() is None for process in processes):
        time.sleep(0.05)


def run_side_by_side(
    jobs: Sequence[Any], force: bool, parallel: int | None = None, after: dict[int, int] | None = None
) -> list[str]:
    """Run the command each job still needs, as many at once as the cores allow (at most `parallel`), each
    with its output in `job.log_path` and a progress bar read from that log, labelled `job.label`
    ("training", "evaluation") and counted in `job.unit` ("step", "trial").

    The runs of one label share the cores equally (two training runs on 2 cores: one thread each; a lone
    run: both). `after` maps the index of a job in `jobs` to the index of the job it waits for (an evaluation
    waits for the training of its checkpoint): its command is asked for only once that job has finished, and
    it starts as soon as cores are free, ahead of the jobs still queued, so one model's evaluations run while
    the other model still trains, and before the next training that has not started.

    A job needs `name`, `label`, `unit`, `log_path`, `command(force)` (None when there is nothing to do) and
    `finished()`. Returns "ran" or "reused" for each job, in order. Raises when a run fails (a non-zero exit,
    or not `finished()` afterwards), once every other run has finished, naming the log that holds its
    output; a job waiting for a failed one does not run. An interrupt stops the running commands.
    """
    after = after or {}
    status = ["reused"] * len(jobs)
    done: set[int] = set()  # jobs finished (reused or run), which others may wait for
    queue: list[tuple[int, list[str]]] = []
    waiting = [i for i in range(len(jobs)) if i in after]
    for i, job in enumerate(jobs):
        if i not in after:
            if (cmd := job.command(force)) is None:
                done.add(i)
            else:
                queue.append((i, cmd))
    if not queue and not waiting:
        return status
    total = cores()
    limit = max(1, parallel or total)
    threads = {}  # per label: an equal share of the cores among that label's runs
    for label in {job.label for job in jobs}:
        count = sum(jobs[i].label == label for i in [*(i for i, _ in queue), *waiting])
        threads[label] = max(1, total // max(1, min(limit, total, count)))
    log.info("%s", "; ".join(f"{label}: {n} thread(s) per run" for label, n in sorted(threads.items())))
    running: list[tuple[int, list[str], subprocess.Popen]] = []
    failed: list[int] = []
    skipped: list[int] = []  # waited for a job that failed
    bars: dict[int, tqdm] = {}
    scratch: dict[int, str] = {}  # per running job: its TMPDIR (`child_tmpdir`)
    try:
        while queue or running or waiting:
            ready = []
            for i in list(waiting):
                if after[i] in done:
                    waiting.remove(i)
                    if (cmd := jobs[i].command(force)) is None:
                        done.add(i)
                    else:
                        ready.append((i, cmd))
                elif after[i] in failed or after[i] in skipped:
                    waiting.remove(i)
                    skipped.append(i)
                    log.error("%s %s not run: %s failed", jobs[i].label, jobs[i].name, jobs[after[i]].name)
            # A finished run's evaluations go ahead of the trainings still queued (a study's next training
            # seed), so each run's results are in as soon as it has trained, not after the last training.
            queue[:0] = ready
            busy = sum(threads[jobs[i].label] for i, _, _ in running)
            for i, cmd in list(queue):
                job = jobs[i]
                if len(running) >= limit or (running and busy + threads[job.label] > total):
                    continue
                queue.remove((i, cmd))
                busy += threads[job.label]
                n = str(threads[job.label])
                log.info("$ %s  > %s", " ".join(cmd), job.log_path)
                resume = "--resume=true" in cmd  # a resumed run continues its log; a new run starts one
                scratch[i] = child_tmpdir(job.label)
                with open(job.log_path, "ab" if resume else "wb") as out:
                    process = subprocess.Popen(
                        cmd,
                        env=child_env(OMP_NUM_THREADS=n, MKL_NUM_THREADS=n, TMPDIR=scratch[i]),
                        stdout=out,
                        stderr=subprocess.STDOUT,
                    )
                running.append((i, cmd, process))
                bars[i] = tqdm(desc=f"{job.label} {job.name}", unit=job.unit, position=len(bars), leave=True)
            if not running:
                continue  # only jobs waiting for a failed one were left, and were dropped above
            wait_for_any_exit([process for _, _, process in running], seconds=2.0)
            for i, cmd, process in list(running):
                job = jobs[i]
                progress = read_progress(job.log_path)
                if progress is not None:
                    bars[i].total = progress[1]
                    bars[i].update(progress[0] - bars[i].n)
                if process.poll() is None:
                    continue
                running.remove((i, cmd, process))
                shutil.rmtree(scratch.pop(i), ignore_errors=True)
                if process.returncode != 0 or not job.finished():
                    failed.append(i)
                    log.error(
                        "%s for %s failed (exit %s); its output is in %s:\n%s",
                        Path(cmd[0]).name,
                        job.name,
                        process.returncode,
                        job.log_path,
                        log_tail(job.log_path),
                    )
                else:
                    status[i] = "ran"
                    done.add(i)
    finally:
        # Interrupted: stop the children (a training run's checkpoints stay for a resume).
        for _, _, process in running:
            process.terminate()
        for _, _, process in running:
            with contextlib.suppress(subprocess.TimeoutExpired):
                process.wait(timeout=30)
        for folder in scratch.values():
            shutil.rmtree(folder, ignore_errors=True)
        for bar in bars.values():
            bar.close()
    if failed:
        labels = list(dict.fromkeys(jobs[i].label for i in sorted(failed)))
        message = "; ".join(
            f"{label} failed for "
            + ", ".join(
                f"{jobs[i].name} (see {jobs[i].log_path})" for i in sorted(failed) if jobs[i].label == label
            )
            for label in labels
        )
        if skipped:
            message += "; not run, since what they wait for failed: " + ", ".join(
                f"{jobs[i].label} {jobs[i].name}" for i in sorted(skipped)
            )
        raise RuntimeError(message)
    return status


def run_training_jobs(jobs: Sequence[TrainJob], force: bool = False, parallel: int | None = None) -> dict:
    """Run every unfinished job with the stock lerobot-train, side by side (`run_side_by_side`).

    Returns {job name: "ran" | "reused"} (the name is the model, with the seed when the job sets one). Raises
    when a run fails, after the others have finished, naming the log that holds its output.
    """
    return dict(zip((job.name for job in jobs), run_side_by_side(jobs, force, parallel), strict=True))
