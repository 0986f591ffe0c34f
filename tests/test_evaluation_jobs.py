"""The side-by-side evaluation runner of `make demo` / `make study` (its success path runs in test_demo.py)."""

import json
from pathlib import Path

import draccus
import pytest
from gym_forceps.hashes import code_sha256, constants_sha256, scene_sha256

from lerobot_tairnn.env_config import ToolHiddenWindow
from lerobot_tairnn.evaluate import ForcepsEvalConfig
from lerobot_tairnn.evaluation_jobs import EvalJob, run_evaluation_jobs


def fake_evaluation(job: EvalJob) -> None:
    """What the evaluator leaves in `job.eval_dir` for `job`'s settings."""
    job.eval_dir.mkdir(parents=True)
    (job.eval_dir / "table1.json").write_text("{}")
    run = {
        "checkpoint": str(job.checkpoint),
        "distractors": job.distractors,
        "trials_per_area": job.trials_per_area,
        "seed": job.seed,
        "steps": job.steps,
        "use_amp": False,
        "scene_sha256": scene_sha256(),
        "constants_sha256": constants_sha256(),
        "code_sha256": code_sha256(),
        "policy_overrides": job.policy_overrides,
    }
    (job.eval_dir / "run_info.json").write_text(json.dumps(run))


def test_the_command_asks_the_evaluator_for_the_jobs_settings(tmp_path):
    job = EvalJob(
        tmp_path / "ckpt", tmp_path / "sarnn-strong", "strong", 7, seed=3, steps=50, save_frames=True
    )
    cmd = job.command()
    assert Path(cmd[0]).name == "lerobot-tairnn-eval"
    cfg = draccus.parse(ForcepsEvalConfig, args=cmd[1:])
    assert (cfg.policy.path, cfg.policy.device) == (str(job.checkpoint), "cpu")
    assert (cfg.env.distractors, cfg.env.steps, cfg.eval.trials_per_area, cfg.eval.batch_size) == (
        "strong",
        50,
        7,
        5,
    )
    assert (cfg.seed, cfg.save_frames, cfg.output_dir) == (3, True, job.eval_dir)


def test_a_matching_evaluation_is_reused_and_one_with_other_settings_is_redone(tmp_path):
    job = EvalJob(tmp_path / "ckpt", tmp_path / "sarnn", "paper", 10)
    fake_evaluation(job)
    assert job.command() is None
    assert run_evaluation_jobs([job]) == {"sarnn": "reused"}
    other = EvalJob(job.checkpoint, job.eval_dir, "paper", 3)  # same folder, fewer trials
    assert other.command() is not None
    assert list(job.eval_dir.iterdir()) == []  # the old result is gone, not mixed with the new one


def test_an_evaluation_is_reused_when_its_checkpoint_is_spelled_another_way(tmp_path, monkeypatch):
    # make demo run once with --output_dir=outputs/demo and once with the same folder's absolute path
    monkeypatch.chdir(tmp_path)
    (tmp_path / "outputs" / "ckpt").mkdir(parents=True)
    relative = EvalJob(Path("outputs/ckpt"), tmp_path / "outputs" / "sarnn", "paper", 10)
    fake_evaluation(relative)
    assert EvalJob(tmp_path / "outputs" / "ckpt", relative.eval_dir, "paper", 10).command() is None
    assert EvalJob(
        tmp_path / "outputs" / ".." / "outputs" / "ckpt", relative.eval_dir, "paper", 10
    ).finished()
    (tmp_path / "other").mkdir()
    assert not EvalJob(tmp_path / "other", relative.eval_dir, "paper", 10).finished()


def test_a_failed_evaluation_raises_naming_its_log_and_the_other_run_finishes(tmp_path):
    jobs = [EvalJob(tmp_path / f"no_checkpoint_{n}", tmp_path / "evals" / n, "paper", 1) for n in ("a", "b")]
    with pytest.raises(RuntimeError, match=r"evaluation failed for a \(see .*a/eval\.log\), b"):
        run_evaluation_jobs(jobs)
    for job in jobs:
        assert "no_checkpoint" in job.log_path.read_text()  # the evaluator's own error, kept for the user


def test_an_ablation_is_asked_for_by_flag_and_kept_apart_from_the_checkpoints_own_evaluation(tmp_path):
    ablation = EvalJob(
        tmp_path / "ckpt", tmp_path / "tairnn-constant-query", "paper", 10, query_position="constant"
    )
    cfg = draccus.parse(ForcepsEvalConfig, args=ablation.command()[1:])
    assert cfg.policy.query_position == "constant"
    ablation.eval_dir.rmdir()  # what the command made ready for the evaluator
    fake_evaluation(ablation)
    assert ablation.command() is None  # a matching ablation is reused
    # ... but is not the checkpoint's own evaluation, nor the other way round
    assert EvalJob(ablation.checkpoint, ablation.eval_dir, "paper", 10).command() is not None
    own = EvalJob(tmp_path / "ckpt", tmp_path / "tairnn", "paper", 10)
    fake_evaluation(own)
    assert EvalJob(own.checkpoint, own.eval_dir, "paper", 10, query_position="constant").command() is not None


def test_an_evaluation_with_the_tool_hidden_is_kept_apart_from_the_checkpoints_own(tmp_path):
    from_start = ToolHiddenWindow(0)
    hidden = EvalJob(tmp_path / "ckpt", tmp_path / "sarnn-tool-hidden-0", "paper", 10, tool_hidden=from_start)
    fake_evaluation(hidden)
    info = hidden.eval_dir / "run_info.json"
    info.write_text(json.dumps({**json.loads(info.read_text()), "hide_tool_from_step": 0}))
    assert hidden.finished()
    assert not EvalJob(hidden.checkpoint, hidden.eval_dir, "paper", 10).finished()
    later = ToolHiddenWindow(20)
    assert not EvalJob(hidden.checkpoint, hidden.eval_dir, "paper", 10, tool_hidden=later).finished()
    # One that showed the tool again from step 30 is not the hidden-to-the-end one, but the 0-30 window's.
    info.write_text(json.dumps({**json.loads(info.read_text()), "hide_tool_until_step": 30}))
    assert not hidden.finished()
    window = ToolHiddenWindow(0, 30)
    assert EvalJob(hidden.checkpoint, hidden.eval_dir, "paper", 10, tool_hidden=window).finished()
    command = EvalJob(hidden.checkpoint, tmp_path / "y", "paper", 1, tool_hidden=from_start).command()
    assert draccus.parse(ForcepsEvalConfig, args=command[1:]).env.hide_tool_from_step == 0
    command = EvalJob(
        hidden.checkpoint, tmp_path / "w", "paper", 1, tool_hidden=ToolHiddenWindow(10, 20)
    ).command()
    env = draccus.parse(ForcepsEvalConfig, args=command[1:]).env
    assert (env.hide_tool_from_step, env.hide_tool_until_step) == (10, 20)
    assert "--env.hide_tool_from_step" not in " ".join(
        EvalJob(hidden.checkpoint, tmp_path / "x", "paper", 1).command()
    )


def test_a_window_of_hidden_steps_reads_as_the_pipelines_flags_write_it():
    assert ToolHiddenWindow.parse("20") == ToolHiddenWindow(20) and ToolHiddenWindow(20).tag == "20"
    window = ToolHiddenWindow.parse("0-20")
    assert (window.from_step, window.until_step, window.tag) == (0, 20, "0-20")
    assert (window.steps_text, ToolHiddenWindow(20).steps_text) == ("steps 0-19", "from step 20")
    assert window.env_flags() == ["--env.hide_tool_from_step=0", "--env.hide_tool_until_step=20"]
    assert ToolHiddenWindow.of_table({"hide_tool_from_step": 0, "hide_tool_until_step": 20}) == window
    assert ToolHiddenWindow.of_table({"hide_tool_from_step": None}) is None
    for bad, reason in (("x", "not a window"), ("20-10", "must come after"), ("-5", "not a window")):
        with pytest.raises(ValueError, match=reason):
            ToolHiddenWindow.parse(bad)
