"""The side-by-side lerobot-train runner of `make demo` / `make study` (its success path runs in
test_demo.py)."""

import json
from pathlib import Path

import pytest

from lerobot_tairnn.training_jobs import TrainJob, read_progress, run_training_jobs

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def test_progress_is_read_from_the_last_bar_update(tmp_path):
    log = tmp_path / "run.log"
    assert read_progress(log) is None
    log.write_bytes(
        b"INFO starting\nTraining:   0%|  | 0/40 [00:00<?]\rTraining:  30%|## | 12/40 [00:05<00:11]"
    )
    assert read_progress(log) == (12, 40)


def test_a_missing_config_is_named_before_anything_runs(tmp_path):
    job = TrainJob(
        "sarnn", tmp_path / "data", tmp_path / "train" / "sarnn", tmp_path / "nope.json", "local/x"
    )
    with pytest.raises(FileNotFoundError, match="nope.json"):
        run_training_jobs([job])


def test_a_failed_run_raises_naming_its_log_and_the_other_run_finishes(tmp_path):
    config = json.loads((CONFIGS / "train_sarnn_quick.json").read_text())
    config.update(steps=1, save_freq=1, num_workers=0)
    config_path = tmp_path / "train_sarnn.json"
    config_path.write_text(json.dumps(config))
    jobs = [
        TrainJob(name, tmp_path / f"no_dataset_{name}", tmp_path / "train" / name, config_path, "local/none")
        for name in ("a", "b")
    ]
    with pytest.raises(RuntimeError, match=r"training failed for a \(see .*a\.log\), b"):
        run_training_jobs(jobs)
    for job in jobs:
        assert job.log_path.stat().st_size > 0  # each run's output was kept for the user
