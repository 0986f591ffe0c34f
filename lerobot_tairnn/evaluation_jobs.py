"""Evaluations of `make demo` and `make study`: lerobot-tairnn-eval runs, several at once.

An evaluation steps its envs, renders their frames and runs the policy one after the other, on one core
(the evaluator keeps torch to one thread), so on the 2-core CPU two evaluations side by side finish in about
half the time of one after the other: the demo's two `paper` evaluations took 93 s side by side against 173 s
in turn (2026-12-16, a 2-core Xeon without bfloat16 instructions), with identical results, since each run's
numbers depend only on its checkpoint, settings and seed. `run_evaluation_jobs` runs every evaluation not
already done with `run_side_by_side`, as the training runs are: each run's output goes to `<eval_dir>/eval.log`,
with one progress bar per run read from it.
"""

import json
import logging
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lerobot_tairnn.env_config import ToolHiddenWindow
from lerobot_tairnn.training_jobs import console_script, run_side_by_side
from lerobot_tairnn.trial_stats import AREAS, same_checkpoint

log = logging.getLogger("lerobot_tairnn.evaluation_jobs")


def evaluation_complete(
    eval_dir: Path,
    checkpoint: Path,
    distractors: str,
    trials_per_area: int,
    seed: int,
    steps: int,
    save_frames: bool,
    policy_overrides: dict[str, Any] | None = None,
    tool_hidden: ToolHiddenWindow | None = None,
) -> bool:
    """Whether `eval_dir` holds an evaluation of this checkpoint with these settings, newer than it, made on
    the installed simulation (scene, constants, code) with the checkpoint's own `use_amp` (what the evaluator
    now does by default), with the config fields `policy_overrides` set in place of the checkpoint's (none:
    an ablation is not the checkpoint's own evaluation) and with the tool hidden over the same steps
    (`tool_hidden`; None: in view throughout)."""
    from gym_forceps.hashes import compare_hashes

    from lerobot_tairnn.predictive_rnn import amp_runs_natively

    table, info = Path(eval_dir) / "table1.json", Path(eval_dir) / "run_info.json"
    if not (table.is_file() and info.is_file()):
        return False
    run = json.loads(info.read_text())
    policy_config = Path(checkpoint) / "config.json"
    saved = json.loads(policy_config.read_text()) if policy_config.is_file() else {}
    # What the evaluator runs: loading the config switches AMP off where it would be emulated.
    use_amp = bool(saved.get("use_amp")) and amp_runs_natively(saved.get("device"))
    same = (
        same_checkpoint(run.get("checkpoint"), checkpoint)
        and run.get("distractors") == distractors
        and run.get("trials_per_area") == trials_per_area
        and run.get("seed") == seed
        and run.get("steps") == steps
        and run.get("use_amp", False) == use_amp  # evaluations from before the flag ran in fp32
        and run.get("policy_overrides", {}) == (policy_overrides or {})
        and ToolHiddenWindow.of_table(run) == tool_hidden
        and "scene_sha256" in run
        # evaluations from before the constants and code hashes are trusted, as their datasets are
        and not compare_hashes(run)[0]
    )
    weights = Path(checkpoint) / "model.safetensors"
    fresh = not weights.exists() or table.stat().st_mtime >= weights.stat().st_mtime
    frames_ok = not save_frames or all((Path(eval_dir) / "frames" / f"{a}.npz").is_file() for a in AREAS)
    return same and fresh and frames_ok


@dataclass(frozen=True)
class EvalJob:
    """One lerobot-tairnn-eval run: the checkpoint at `checkpoint` under `distractors`, into `eval_dir`."""

    label = "evaluation"  # how `run_side_by_side` names the run and counts its progress
    unit = "trial"

    checkpoint: Path
    eval_dir: Path
    distractors: str
    trials_per_area: int
    seed: int = 0
    steps: int = 100
    save_frames: bool = False
    batch_size: int = 5
    # TAIRNN's `query_position` in place of the checkpoint's (the ablation; see TAIRNNConfig); None keeps it.
    query_position: str | None = None
    # The control steps whose frames leave the tool out (the env's hide_tool_from/until_step); None shows it.
    tool_hidden: ToolHiddenWindow | None = None

    @property
    def policy_overrides(self) -> dict[str, Any]:
        return {} if self.query_position is None else {"query_position": self.query_position}

    @property
    def name(self) -> str:
        return Path(self.eval_dir).name

    @property
    def log_path(self) -> Path:
        return Path(self.eval_dir) / "eval.log"

    def finished(self) -> bool:
        return evaluation_complete(
            self.eval_dir,
            self.checkpoint,
            self.distractors,
            self.trials_per_area,
            self.seed,
            self.steps,
            self.save_frames,
            self.policy_overrides,
            self.tool_hidden,
        )

    def command(self, force: bool = False) -> list[str] | None:
        """The evaluator command still needed, None when a matching evaluation is already there. An
        evaluation that does not match (other settings, an older checkpoint, unfinished) is deleted first."""
        eval_dir = Path(self.eval_dir)
        if not force and self.finished():
            log.info("evaluation %s is up to date: reused", eval_dir)
            return None
        if eval_dir.exists():
            shutil.rmtree(eval_dir)
        eval_dir.mkdir(parents=True)
        return [
            console_script("lerobot-tairnn-eval"),
            f"--policy.path={self.checkpoint}",
            "--policy.device=cpu",
            f"--env.distractors={self.distractors}",
            f"--env.steps={self.steps}",
            f"--eval.trials_per_area={self.trials_per_area}",
            f"--eval.batch_size={self.batch_size}",
            f"--seed={self.seed}",
            f"--save_frames={str(self.save_frames).lower()}",
            f"--output_dir={eval_dir}",
            *(f"--policy.{name}={value}" for name, value in self.policy_overrides.items()),
            *([] if self.tool_hidden is None else self.tool_hidden.env_flags()),
        ]


def run_evaluation_jobs(jobs: Sequence[EvalJob], force: bool = False, parallel: int | None = None) -> dict:
    """Run every evaluation not already done, up to `parallel` at once (default: one per core).

    Returns {job name: "ran" | "reused"}. Raises when a run fails, after the others have finished, naming
    the log that holds its output; finished evaluations stay.
    """
    return dict(zip((job.name for job in jobs), run_side_by_side(jobs, force, parallel), strict=True))
