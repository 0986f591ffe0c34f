"""The side-by-side lerobot-train runner of `make demo` / `make study` (its success path runs in
test_demo.py)."""

import json
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from gym_forceps.hashes import code_sha256, constants_sha256, scene_sha256

from lerobot_tairnn import training_jobs
from lerobot_tairnn.camera_info import write_camera_info
from lerobot_tairnn.env_config import ToolHiddenWindow
from lerobot_tairnn.training_jobs import (
    TrainJob,
    check_train_flags,
    dataset_fingerprint,
    read_progress,
    resolved_train_config,
    run_side_by_side,
    run_training_jobs,
    trained_on_path,
)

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
    jobs[0].log_path.parent.mkdir(parents=True)
    jobs[0].log_path.write_bytes(b"an earlier run: 1500/1500 [")
    with pytest.raises(RuntimeError, match=r"training failed for a \(see .*a\.log\), b"):
        run_training_jobs(jobs)
    for job in jobs:
        assert job.log_path.stat().st_size > 0  # each run's output was kept for the user
    assert b"an earlier run" not in jobs[0].log_path.read_bytes()  # a new run starts a new log


@dataclass
class TimedJob:
    """A job for `run_side_by_side` that sleeps, then writes when it started and ended (or fails)."""

    name: str
    label: str
    folder: Path
    seconds: float = 0.0
    fails: bool = False
    unit = "step"
    asked = False

    @property
    def log_path(self) -> Path:
        return self.folder / f"{self.name}.log"

    def times(self) -> list[float]:
        return json.loads((self.folder / f"{self.name}.json").read_text())

    def finished(self) -> bool:
        return (self.folder / f"{self.name}.json").is_file()

    def command(self, force: bool = False) -> list[str]:
        self.asked = True
        code = (
            f"import json, sys, time; start = time.time(); time.sleep({self.seconds}); "
            f"sys.exit(1) if {self.fails} else open({str(self.folder / self.name)!r} + '.json', 'w').write("
            "json.dumps([start, time.time()]))"
        )
        return [sys.executable, "-c", code]


def test_an_evaluation_starts_when_its_training_ends_while_the_other_training_goes_on(tmp_path, monkeypatch):
    monkeypatch.setattr(training_jobs, "cores", lambda: 2)
    short, long_ = TimedJob("short", "training", tmp_path, 0.5), TimedJob("long", "training", tmp_path, 5.0)
    evaluations = [TimedJob(f"eval{i}", "evaluation", tmp_path, 0.5) for i in range(2)]
    status = run_side_by_side([short, long_, *evaluations], False, after={2: 0, 3: 1})
    assert status == ["ran"] * 4
    first, second = (job.times() for job in evaluations)
    assert short.times()[1] <= first[0] < long_.times()[1]  # on the core the short run freed
    assert second[0] >= long_.times()[1]  # waited for its own training


def test_a_finished_runs_evaluation_goes_ahead_of_a_training_not_yet_started(tmp_path, monkeypatch):
    # A study with several training seeds queues every training first: its results must not wait for them all.
    monkeypatch.setattr(training_jobs, "cores", lambda: 1)
    first, second = (TimedJob(name, "training", tmp_path, 0.3) for name in ("seed1", "seed2"))
    evaluation = TimedJob("eval_seed1", "evaluation", tmp_path, 0.3)
    assert run_side_by_side([first, second, evaluation], False, after={2: 0}) == ["ran"] * 3
    assert first.times()[1] <= evaluation.times()[0] and evaluation.times()[1] <= second.times()[0]


def test_a_job_waiting_for_a_failed_run_is_not_run_and_is_named(tmp_path, monkeypatch):
    monkeypatch.setattr(training_jobs, "cores", lambda: 2)
    jobs = [
        TimedJob("bad", "training", tmp_path, fails=True),
        TimedJob("good", "training", tmp_path),
        TimedJob("eval_bad", "evaluation", tmp_path),
        TimedJob("eval_good", "evaluation", tmp_path),
    ]
    with pytest.raises(
        RuntimeError,
        match=r"training failed for bad \(see .*bad\.log\); not run, since what they wait for failed: "
        r"evaluation eval_bad$",
    ):
        run_side_by_side(jobs, False, after={2: 0, 3: 1})
    assert not jobs[2].asked and jobs[3].finished()  # the other model's evaluation still ran


def test_each_run_gets_its_own_temporary_folder_removed_when_it_ends(tmp_path, monkeypatch):
    # LeRobot 0.6.1 leaves a policy config's copy in the temporary folder of every evaluation.
    monkeypatch.setattr(training_jobs, "cores", lambda: 2)
    leaky = (
        "import json, os, sys, tempfile; f = tempfile.NamedTemporaryFile('w', suffix='.json', delete=False); "
        "f.close(); open(sys.argv[1], 'w').write(json.dumps([os.environ['TMPDIR'], f.name]))"
    )

    @dataclass
    class LeakyJob(TimedJob):
        def command(self, force: bool = False) -> list[str]:
            return [sys.executable, "-c", leaky, str(self.folder / f"{self.name}.json")]

    jobs = [LeakyJob("a", "training", tmp_path), LeakyJob("b", "evaluation", tmp_path)]
    assert run_side_by_side(jobs, False, after={1: 0}) == ["ran", "ran"]
    (folder_a, file_a), (folder_b, file_b) = (job.times() for job in jobs)
    assert folder_a != folder_b and Path(file_a).parent == Path(folder_a)
    assert Path(folder_a).name.startswith("lerobot-tairnn-training-")
    assert not Path(folder_a).exists() and not Path(folder_b).exists()


def fake_finished_run(train_dir: Path, train_config: dict) -> None:
    """The checkpoint layout lerobot-train leaves after its last step (weights omitted)."""
    model = train_dir / "checkpoints" / f"{train_config['steps']:06d}" / "pretrained_model"
    model.mkdir(parents=True)
    (model / "config.json").write_text(json.dumps(train_config["policy"]))
    (model / "train_config.json").write_text(json.dumps(train_config))
    (train_dir / "checkpoints" / "last").symlink_to(model.parent.name)


def test_a_finished_run_is_reused_only_while_its_config_is_unchanged(tmp_path):
    config_path = CONFIGS / "train_tairnn_quick.json"
    saved = resolved_train_config(config_path)
    job = TrainJob("tairnn", tmp_path / "data", tmp_path / "train" / "tairnn", config_path, "local/x")
    fake_finished_run(job.train_dir, saved)
    assert run_training_jobs([job]) == {"tairnn": "reused"}

    saved["policy"]["optimizer_lr"] = 0.5
    saved["policy"]["augmentation"]["state_noise_std"] = 0.0
    job.train_dir = tmp_path / "train" / "tairnn_other"
    fake_finished_run(job.train_dir, saved)
    with pytest.raises(
        ValueError, match=r"state_noise_std: 0.0 -> 0.2; policy.optimizer_lr: 0.5 -> 0.002\). Delete"
    ):
        run_training_jobs([job])
    assert (job.train_dir / "checkpoints" / "last" / "pretrained_model" / "config.json").is_file()


def test_a_resolved_config_follows_edits_of_its_file_and_is_the_callers_own(tmp_path):
    config = json.loads((CONFIGS / "train_sarnn_quick.json").read_text())
    config_path = tmp_path / "train_sarnn.json"
    config_path.write_text(json.dumps(config))
    first = resolved_train_config(config_path)
    first["steps"] = -1  # the caller's copy: the next call does not see it
    assert resolved_train_config(config_path)["steps"] == config["steps"]
    config_path.write_text(json.dumps({**config, "steps": config["steps"] + 7}))
    assert resolved_train_config(config_path)["steps"] == config["steps"] + 7
    assert resolved_train_config(config_path, ["--batch_size=3"])["batch_size"] == 3


def test_a_setting_newer_than_the_run_counts_as_changed_only_when_set_off_its_default(tmp_path):
    # A run from before a setting existed did what the setting's default does.
    config = json.loads((CONFIGS / "train_tairnn_quick.json").read_text())
    del config["policy"]["point_temperature"]  # the field's default, null, as the run did
    config_path = tmp_path / "train_tairnn.json"
    config_path.write_text(json.dumps(config))
    saved = resolved_train_config(config_path)
    del saved["policy"]["point_temperature"], saved["policy"]["augmentation"]["hue"]
    job = TrainJob("tairnn", tmp_path / "data", tmp_path / "train" / "tairnn", config_path, "local/x")
    fake_finished_run(job.train_dir, saved)
    assert run_training_jobs([job]) == {"tairnn": "reused"}

    config["policy"].update(point_temperature=0.01, augmentation={"hue": 0.05})
    config_path.write_text(json.dumps(config))
    with pytest.raises(
        ValueError,
        match=r"augmentation.hue: \(unknown to the run, so 0.0\) -> 0.05; "
        r"policy.point_temperature: \(unknown to the run, so null\) -> 0.01\)",
    ):
        run_training_jobs([job])


def fake_dataset(root: Path, frames: int) -> None:
    (root / "meta").mkdir(parents=True, exist_ok=True)
    (root / "meta" / "info.json").write_text(json.dumps({"total_episodes": 1, "total_frames": frames}))
    (root / "meta" / "stats.json").write_text(json.dumps({"observation.state": {"mean": [0.1 * frames]}}))


def test_a_finished_run_is_reused_only_on_the_recording_it_was_trained_on(tmp_path, caplog):
    config_path = CONFIGS / "train_sarnn_quick.json"
    data = tmp_path / "data"
    fake_dataset(data, frames=140)
    job = TrainJob("sarnn", data, tmp_path / "train" / "sarnn", config_path, "local/x")
    command = job.command()
    assert command[0].endswith("lerobot-train")  # a fresh run notes the recording it starts on
    assert json.loads(trained_on_path(job.train_dir).read_text())["fingerprint"] == dataset_fingerprint(data)
    fake_finished_run(job.train_dir, resolved_train_config(config_path))
    assert job.command() is None

    fake_dataset(data, frames=150)  # recorded again, e.g. after `lerobot-tairnn-record` with other episodes
    with pytest.raises(
        ValueError, match=r"was recorded again after the run started\. Delete .*sarnn to train"
    ):
        job.command()
    assert (job.train_dir / "checkpoints" / "last" / "pretrained_model" / "config.json").is_file()
    shutil.rmtree(data)
    with pytest.raises(ValueError, match="no longer at"):
        job.command()

    trained_on_path(job.train_dir).unlink()  # a run from before the note: trusted, with a warning
    with caplog.at_level("WARNING"):
        assert job.command() is None
    assert "does not say which recording" in caplog.text


def test_the_study_reuses_the_demo_runs_only_while_their_settings_match(tmp_path, monkeypatch):
    from lerobot_tairnn import demo, study

    monkeypatch.setattr(demo, "dataset_episodes", lambda root: 15)
    for model in demo.MODELS:
        fake_finished_run(tmp_path / "train" / model, resolved_train_config(demo.train_config_path(model)))
    assert study.demo_run_reusable(tmp_path, 15, seed=0, config_dir=None)
    # a dataset without the setting was recorded with the draw from each seed
    assert not study.demo_run_reusable(tmp_path, 15, seed=0, config_dir=None, initial_areas="cycle")
    write_camera_info(tmp_path / "data", {"env": {}, "recording": {"seed": 0}})
    assert study.demo_run_reusable(tmp_path, 15, seed=0, config_dir=None)
    assert not study.demo_run_reusable(tmp_path, 15, seed=3, config_dir=None)  # another recording seed

    stale = resolved_train_config(demo.train_config_path("sarnn"))
    stale["policy"]["augmentation"]["state_noise_std"] = 0.05
    shutil.rmtree(tmp_path / "train" / "sarnn")
    fake_finished_run(tmp_path / "train" / "sarnn", stale)
    assert not study.demo_run_reusable(tmp_path, 15, seed=0, config_dir=None)

    shutil.rmtree(tmp_path / "train" / "sarnn")
    fake_finished_run(tmp_path / "train" / "sarnn", resolved_train_config(demo.train_config_path("sarnn")))
    fake_dataset(tmp_path / "data", frames=140)
    trained_on_path(tmp_path / "train" / "sarnn").write_text(
        json.dumps({"fingerprint": "an older recording"})
    )
    assert not study.demo_run_reusable(tmp_path, 15, seed=0, config_dir=None)


def test_the_study_copies_the_demos_evaluation_only_when_made_with_its_settings(tmp_path):
    from lerobot_tairnn import study

    checkpoint = tmp_path / "train" / "sarnn" / "checkpoints" / "last" / "pretrained_model"
    demo_eval = tmp_path / "demo" / "sarnn"
    (demo_eval / "frames").mkdir(parents=True)
    (demo_eval / "frames" / "I.npz").write_bytes(b"frames")
    (demo_eval / "table1.json").write_text("{}")
    run = {
        "checkpoint": str(checkpoint),
        "distractors": "paper",
        "trials_per_area": 10,
        "seed": 0,
        "steps": 100,
        "use_amp": False,
        "scene_sha256": "0" * 64,
    }
    (demo_eval / "run_info.json").write_text(json.dumps(run))
    settings = (checkpoint, "paper", 10, 0, 100)
    eval_dir = tmp_path / "study" / "sarnn-15demos-paper"
    assert not study.adopt_demo_evaluation(demo_eval, eval_dir, *settings)  # made on another scene
    run.update(scene_sha256=scene_sha256(), constants_sha256="0" * 64)
    (demo_eval / "run_info.json").write_text(json.dumps(run))
    assert not study.adopt_demo_evaluation(demo_eval, eval_dir, *settings)  # with other constants
    run.update(constants_sha256=constants_sha256(), code_sha256="0" * 64)
    (demo_eval / "run_info.json").write_text(json.dumps(run))
    assert not study.adopt_demo_evaluation(demo_eval, eval_dir, *settings)  # from other simulation code
    run["code_sha256"] = code_sha256()
    checkpoint.mkdir(parents=True)
    (checkpoint / "config.json").write_text(json.dumps({"type": "sarnn", "use_amp": True}))
    (demo_eval / "run_info.json").write_text(json.dumps(run))
    assert not study.adopt_demo_evaluation(demo_eval, eval_dir, *settings)  # fp32, the checkpoint says amp
    run["use_amp"] = True
    (demo_eval / "run_info.json").write_text(json.dumps(run))

    other_eval = tmp_path / "study" / "sarnn-15demos-paper-3trials"
    assert not study.adopt_demo_evaluation(demo_eval, other_eval, checkpoint, "paper", 3, 0, 100)
    assert not other_eval.exists()

    assert study.adopt_demo_evaluation(demo_eval, eval_dir, *settings)
    assert json.loads((eval_dir / "run_info.json").read_text()) == run
    assert (eval_dir / "table1.json").is_file() and not (eval_dir / "frames").exists()
    assert not study.adopt_demo_evaluation(demo_eval, eval_dir, *settings)  # already there

    # the demo's constant-query evaluation is adopted as the study's constant-query one, never as its own
    (demo_eval / "run_info.json").write_text(
        json.dumps({**run, "policy_overrides": {"query_position": "constant"}})
    )
    ablation_dir = tmp_path / "study" / "sarnn-15demos-paper-constant-query"
    assert not study.adopt_demo_evaluation(demo_eval, ablation_dir, *settings)
    assert study.adopt_demo_evaluation(demo_eval, ablation_dir, *settings, {"query_position": "constant"})


def test_the_study_trains_longer_the_more_demonstrations():
    from lerobot_tairnn.study import training_steps

    assert [training_steps(1500, n) for n in (5, 15, 45, 135)] == [1500, 1500, 2250, 3000]
    assert [training_steps(1500, n, growth=0) for n in (15, 45, 135)] == [1500, 1500, 1500]


def test_a_finished_run_is_reused_only_for_the_steps_asked_for(tmp_path):
    config_path = CONFIGS / "train_sarnn_quick.json"
    data = tmp_path / "data"
    fake_dataset(data, frames=140)
    job = TrainJob("sarnn", data, tmp_path / "train" / "sarnn", config_path, "local/x", steps=3000)
    assert job.command()[-1] == "--steps=3000"
    fake_finished_run(job.train_dir, resolved_train_config(config_path))  # stopped at the preset's 1500
    with pytest.raises(ValueError, match=r"with --steps=3000 asks for \(steps: 1500 -> 3000\)\. Delete"):
        job.command()

    shutil.rmtree(job.train_dir)
    trained = resolved_train_config(config_path)
    trained["steps"] = 3000
    fake_finished_run(job.train_dir, trained)
    assert job.command() is None


def test_the_study_gives_each_model_the_same_steps_growing_with_the_data(tmp_path, monkeypatch):
    from lerobot_tairnn import demo, study

    jobs, captured = [], {}
    monkeypatch.setattr(demo, "record_dataset", lambda *args: "ran")
    monkeypatch.setattr(demo, "train_and_evaluate", lambda ts, es, force: jobs.extend(ts) or "ran")
    monkeypatch.setattr(demo, "load_json", lambda path: {})
    monkeypatch.setattr(
        study, "write_study_report", lambda out, rows, timer, settings, *_: captured.update(settings) or out
    )
    study.run_study(tmp_path, demos=(15, 135), levels=("paper",), demo_dir=None)
    assert {(job.model, job.steps) for job in jobs} == {
        ("sarnn", 1500),
        ("tairnn", 1500),
        ("sarnn", 3000),
        ("tairnn", 3000),
    }
    assert captured["train_steps"] == {
        15: {"sarnn": 1500, "tairnn": 1500},
        135: {"sarnn": 3000, "tairnn": 3000},
    }


def test_a_job_on_another_training_seed_asks_for_it_and_reuses_only_a_run_with_it(tmp_path):
    config_path = CONFIGS / "train_tairnn_quick.json"
    job = TrainJob("tairnn", tmp_path / "data", tmp_path / "train" / "t", config_path, "local/x", seed=2000)
    assert job.name == "tairnn seed 2000"
    assert "--seed=2000" in job.command()
    trained = resolved_train_config(config_path)  # the config's own seed, 1000
    fake_finished_run(job.train_dir, trained)
    with pytest.raises(ValueError, match=r"with --seed=2000 asks for \(seed: 1000 -> 2000\)\. Delete"):
        job.command()
    shutil.rmtree(job.train_dir)
    fake_finished_run(job.train_dir, {**trained, "seed": 2000})
    assert run_training_jobs([job]) == {"tairnn seed 2000": "reused"}


def fake_study(tmp_path, monkeypatch, reuse_demo: bool, **kwargs) -> tuple[list, list, dict]:
    """run_study with recording, training and evaluation replaced by records of what it asked for."""
    from lerobot_tairnn import demo, study

    jobs, evals, captured = [], [], {}
    monkeypatch.setattr(
        demo, "record_dataset", lambda *args: captured.setdefault("recordings", []).append(args) or "ran"
    )

    def evaluate(js, force):
        evals.extend((j.checkpoint, j.eval_dir, j.query_position) for j in js)
        captured.setdefault("eval_jobs", []).extend(js)
        return "ran"

    monkeypatch.setattr(
        demo, "train_and_evaluate", lambda ts, es, force: jobs.extend(ts) or evaluate(es, force)
    )
    monkeypatch.setattr(demo, "load_json", lambda path: {})
    monkeypatch.setattr(
        study,
        "demo_run_reusable",
        lambda *args: captured.setdefault("reuse_checks", []).append(args) or reuse_demo,
    )
    monkeypatch.setattr(
        study,
        "adopt_demo_evaluation",
        lambda *args: captured.setdefault("adopted", []).append(args) and False,
    )
    monkeypatch.setattr(
        study,
        "write_study_report",
        lambda out, rows, t, s, ablation_rows, hidden_rows: (
            captured.update(rows=rows, ablation_rows=ablation_rows, hidden_rows=hidden_rows, settings=s)
            or out
        ),
    )
    kwargs.setdefault("levels", ("paper",))
    study.run_study(tmp_path / "study", demo_dir=tmp_path / "demo", **kwargs)
    captured["evals"] = evals
    return jobs, [e[:2] for e in evals], captured["rows"], captured


def test_the_study_trains_and_evaluates_each_training_seed_in_its_own_folders(tmp_path, monkeypatch):
    jobs, evals, rows, _ = fake_study(tmp_path, monkeypatch, False, demos=(45,), training_seeds=(1000, 2000))
    train = tmp_path / "study" / "train"
    # the configs' own seed keeps the one-seed study's folders (so they are reused); pairs are one seed
    assert [(j.model, j.seed, j.train_dir) for j in jobs] == [
        ("sarnn", None, train / "sarnn-45demos"),
        ("tairnn", None, train / "tairnn-45demos"),
        ("sarnn", 2000, train / "sarnn-45demos-seed2000"),
        ("tairnn", 2000, train / "tairnn-45demos-seed2000"),
    ]
    assert {j.steps for j in jobs} == {2250}
    assert [d.name for _, d in evals] == [
        "sarnn-45demos-paper",
        "tairnn-45demos-paper",
        "sarnn-45demos-seed2000-paper",
        "tairnn-45demos-seed2000-paper",
    ]
    assert evals[3][0] == train / "tairnn-45demos-seed2000" / "checkpoints" / "last" / "pretrained_model"
    assert [(r["model"], r["seed"]) for r in rows] == [
        ("sarnn", 1000),
        ("tairnn", 1000),
        ("sarnn", 2000),
        ("tairnn", 2000),
    ]


def test_the_study_trains_other_seeds_on_the_demos_data_beside_its_reused_runs(tmp_path, monkeypatch):
    jobs, evals, _, _ = fake_study(tmp_path, monkeypatch, True, demos=(15,), training_seeds=(3000, 1000))
    assert [(j.model, j.seed, j.data_root) for j in jobs] == [
        ("sarnn", 3000, tmp_path / "demo" / "data"),
        ("tairnn", 3000, tmp_path / "demo" / "data"),
    ]
    assert evals[2][0] == tmp_path / "demo" / "train" / "sarnn" / "checkpoints" / "last" / "pretrained_model"


def test_the_study_evaluates_every_tairnn_run_with_a_constant_query_when_asked(tmp_path, monkeypatch):
    _, _, rows, captured = fake_study(
        tmp_path, monkeypatch, False, demos=(45,), training_seeds=(1000, 2000), levels=("paper", "strong")
    )
    assert captured["ablation_rows"] == [] and {q for *_, q in captured["evals"]} == {None}
    assert captured["hidden_rows"] == [] and {j.tool_hidden for j in captured["eval_jobs"]} == {None}
    _, _, rows, captured = fake_study(
        tmp_path,
        monkeypatch,
        False,
        demos=(45,),
        training_seeds=(1000, 2000),
        levels=("paper", "strong"),
        constant_query=True,
    )
    ablations = [(d.name, q) for _, d, q in captured["evals"] if q is not None]
    assert ablations == [
        ("tairnn-45demos-paper-constant-query", "constant"),
        ("tairnn-45demos-seed2000-paper-constant-query", "constant"),
        ("tairnn-45demos-strong-constant-query", "constant"),
        ("tairnn-45demos-seed2000-strong-constant-query", "constant"),
    ]
    assert [(r["model"], r["seed"], r["distractors"]) for r in captured["ablation_rows"]] == [
        ("tairnn", 1000, "paper"),
        ("tairnn", 2000, "paper"),
        ("tairnn", 1000, "strong"),
        ("tairnn", 2000, "strong"),
    ]
    assert len(rows) == 8  # the runs' own evaluations are unchanged


def test_the_study_evaluates_every_run_with_the_tool_hidden_when_asked(tmp_path, monkeypatch):
    # (the constant-query test checks that none are made unless asked)
    kwargs = {"training_seeds": (1000, 2000), "levels": ("none", "paper"), "constant_query": True}
    from_start = ToolHiddenWindow(0)
    _, _, rows, captured = fake_study(
        tmp_path, monkeypatch, False, demos=(45,), hide_tool_windows=(from_start,), **kwargs
    )
    hidden = [
        (j.eval_dir.name, j.distractors, j.query_position)
        for j in captured["eval_jobs"]
        if j.tool_hidden == from_start
    ]
    assert hidden == [
        ("sarnn-45demos-paper-tool-hidden-0", "paper", None),
        ("tairnn-45demos-paper-tool-hidden-0", "paper", None),
        ("sarnn-45demos-seed2000-paper-tool-hidden-0", "paper", None),
        ("tairnn-45demos-seed2000-paper-tool-hidden-0", "paper", None),
        ("tairnn-45demos-paper-tool-hidden-0-constant-query", "paper", "constant"),
        ("tairnn-45demos-seed2000-paper-tool-hidden-0-constant-query", "paper", "constant"),
    ]
    assert [(r["model"], r["seed"], r["query_position"]) for r in captured["hidden_rows"]] == [
        ("sarnn", 1000, None),
        ("tairnn", 1000, None),
        ("sarnn", 2000, None),
        ("tairnn", 2000, None),
        ("tairnn", 1000, "constant"),
        ("tairnn", 2000, "constant"),
    ]
    assert {r["tool_hidden"] for r in captured["hidden_rows"]} == {from_start}
    assert captured["settings"]["hide_tool_windows"] == (from_start,)
    assert len(rows) == 8 and len(captured["ablation_rows"]) == 4  # the other evaluations are unchanged
    # Reusing make demo's run, its evaluations with the tool hidden are the ones offered for adoption.
    windows = (ToolHiddenWindow(5), ToolHiddenWindow(0, 20))
    _, _, _, captured = fake_study(tmp_path, monkeypatch, True, demos=(15,), hide_tool_windows=windows)
    offered = {(Path(args[0]).name, Path(args[1]).name, args[-1]) for args in captured["adopted"]}
    assert ("sarnn-tool-hidden-5", "sarnn-15demos-paper-tool-hidden-5", windows[0]) in offered
    assert ("tairnn-tool-hidden-0-20", "tairnn-15demos-paper-tool-hidden-0-20", windows[1]) in offered
    assert ("sarnn", "sarnn-15demos-paper", None) in offered
    command = next(j for j in captured["eval_jobs"] if j.tool_hidden == windows[1]).command()
    assert command[-2:] == ["--env.hide_tool_from_step=0", "--env.hide_tool_until_step=20"]


def test_the_study_report_pairs_each_constant_query_evaluation_with_its_runs_own(tmp_path):
    from lerobot_tairnn import demo, study
    from lerobot_tairnn.evaluate import build_table

    def table(distances):
        trials = [
            {
                "area": a,
                "seed": i,
                "trial_index": 0,
                "min_distance_mm": d,
                "steps_to_min": 9,
                "success": d < 10,
            }
            for i, (a, d) in enumerate(zip(("I", "II", "III", "IV", "V"), distances, strict=True))
        ]
        return build_table("tairnn", "ckpt", "paper", trials)

    def row(model, seed, distances):
        return {"model": model, "demos": 45, "distractors": "paper", "seed": seed, "table": table(distances)}

    rows = [row("sarnn", s, [9.0] * 5) for s in (1000, 2000)]
    rows += [row("tairnn", 1000, [5.0, 6.0, 7.0, 8.0, 9.0]), row("tairnn", 2000, [5.0] * 5)]
    ablation = [
        row("tairnn", 1000, [6.0, 7.0, 8.0, 9.0, 10.0]),
        row("tairnn", 2000, [4.0, 4.0, 5.0, 5.0, 6.0]),
    ]
    settings = {"trials_per_area": 1, "seed": 0, "steps": 100}
    text = study.write_study_report(tmp_path, rows, demo.StageTimer(tmp_path), settings, ablation).read_text()
    assert "## TAIRNN with a constant query" in text
    assert "| 45 | 1000 | +1.00 ± 0.00 mm (closer in 0 of 5) |" in text
    assert "| 45 | 2000 | -0.20 ± 0.37 mm (closer in 2 of 5) |" in text
    assert "| 45 | +0.40 ± 0.60 mm (2) |" in text  # the mean of the two seeds' differences ± SE
    plain = study.write_study_report(tmp_path, rows, demo.StageTimer(tmp_path), settings).read_text()
    assert "constant query" not in plain
    # The tool hidden: each run against its own evaluation in view, and TAIRNN against SARNN.
    hidden = [
        {**row("sarnn", 1000, [12.0] * 5), "query_position": None},
        {**row("tairnn", 1000, [5.0, 6.0, 7.0, 8.0, 12.0]), "query_position": None},
        {**row("tairnn", 1000, [5.0, 6.0, 7.0, 8.0, 12.0]), "query_position": "constant"},
    ]
    from_start = ToolHiddenWindow(0)
    hidden = [{**r, "tool_hidden": from_start} for r in hidden]
    with_hidden = {**settings, "hide_tool_windows": (from_start,)}
    text = study.write_study_report(
        tmp_path, rows, demo.StageTimer(tmp_path), with_hidden, ablation, hidden
    ).read_text()
    assert "## With the tool hidden from step 0" in text
    assert "| SARNN | 45 | 1000 | 100 % → 0 % | 12.00 ± 0.00 | +3.00 ± 0.00 mm (closer in 0 of 5) |" in text
    assert "| TAIRNN | 45 | 1000 | 100 % → 80 % | 7.60 ± 2.70 | +0.60 ± 0.60 mm (closer in 0 of 5) |" in text
    # the constant query against its own evaluation in view (6-10 mm), then both comparisons hidden
    assert (
        "| TAIRNN, constant query | 45 | 1000 | 80 % → 80 % | 7.60 ± 2.70 | -0.40 ± 0.60 mm (closer in 4 of 5) |"
        in text
    )
    assert "| 45 | 1000 | -4.40 ± 1.21 mm (closer in 4 of 5) | +0.00 ± 0.00 mm (closer in 0 of 5) |" in text
    assert "| 45 | 2000 |" not in text.split("## With the tool hidden")[1]  # no seed without hidden runs
    assert "tool hidden" not in plain and "## What each window" not in text  # one window: no comparison
    # Two windows: what each costs, run by run and over the seeds.
    window = ToolHiddenWindow(0, 20)
    hidden += [
        {**row(m, s, [d] * 5), "query_position": None, "tool_hidden": window}
        for m, s, d in (
            ("sarnn", 1000, 10.0),
            ("tairnn", 1000, 8.0),
            ("sarnn", 2000, 11.0),
            ("tairnn", 2000, 5.0),
        )
    ]
    hidden.append({**row("sarnn", 2000, [13.0] * 5), "query_position": None, "tool_hidden": from_start})
    both = {**settings, "hide_tool_windows": (from_start, window)}
    text = study.write_study_report(
        tmp_path, rows, demo.StageTimer(tmp_path), both, ablation, hidden
    ).read_text()
    assert "## With the tool hidden over steps 0-19" in text
    assert "`--env.hide_tool_from_step=0 --env.hide_tool_until_step=20`" in text
    costs = text.split("## What each window of hidden steps costs")[1]
    assert "| Model | Demos | Training seed | Hidden from step 0 | Hidden over steps 0-19 |" in costs
    assert (
        "| SARNN | 45 | 2000 | +4.00 ± 0.00 mm (closer in 0 of 5) | +2.00 ± 0.00 mm (closer in 0 of 5) |"
        in costs
    )
    assert "| TAIRNN | 45 | 2000 | — | +0.00 ± 0.00 mm (closer in 0 of 5) |" in costs
    assert "| SARNN | 45 | +3.50 ± 0.50 mm (2) | +1.50 ± 0.50 mm (2) |" in costs
    assert "| TAIRNN | 45 | +0.60 mm (1) | +0.50 ± 0.50 mm (2) |" in costs  # no SE from one seed
    assert "| TAIRNN, constant query | 45 | -0.40 mm (1) | — |" in costs


def test_the_study_records_with_the_recording_seed_and_evaluates_with_the_seed(tmp_path, monkeypatch):
    *_, captured = fake_study(tmp_path, monkeypatch, False, demos=(15, 45), seed=2, recording_seed=4)
    # the recordings (and the check of the demo's) take the recording seed, the evaluation trials the seed
    assert [args[1:3] for args in captured["recordings"]] == [(15, 4), (45, 4)]
    assert [args[1:3] for args in captured["reuse_checks"]] == [(15, 4), (45, 4)]
    assert {job.seed for job in captured["eval_jobs"]} == {2}
    assert (captured["settings"]["seed"], captured["settings"]["recording_seed"]) == (2, 4)
    *_, captured = fake_study(tmp_path / "default", monkeypatch, False, demos=(15,), seed=2)
    assert captured["recordings"][0][2] == 2  # without it the recording takes the seed, as before


def test_the_study_runs_once_per_recording_seed_and_reports_the_grid(tmp_path, monkeypatch):
    from lerobot_tairnn import demo, study

    recordings, evaluations = [], []
    monkeypatch.setattr(demo, "record_dataset", lambda *args: recordings.append(args[:3]) or "ran")
    monkeypatch.setattr(demo, "train_and_evaluate", lambda ts, es, force: evaluations.extend(es) or "ran")
    monkeypatch.setattr(study, "demo_run_reusable", lambda *args: False)
    monkeypatch.setattr(study, "write_study_report", lambda out, *args: out / "report.md")

    def table(path):  # SARNN moves with the draw only, TAIRNN with the training seed only
        recording = int(path.parts[-3].removeprefix("recording"))
        model, training = path.parent.name.split("-")[0], 2 if "seed2000" in path.parent.name else 1
        distance = 10.0 + recording if model == "sarnn" else 9.0 + training
        return {"model": model, "overall": {"min_distance_mm": {"mean": distance, "sd": 1.0}}}

    monkeypatch.setattr(demo, "load_json", table)
    out = tmp_path / "grid"
    report = study.run_draws(
        out,
        demos=(15,),
        levels=("paper",),
        demo_dir=None,
        training_seeds=(1000, 2000),
        recording_seeds=[1, 2],
    )
    assert recordings == [(out / f"recording{r}" / "data" / "forceps15", 15, r) for r in (1, 2)]
    assert {e.seed for e in evaluations} == {0}  # the same trials for every draw
    assert sorted({e.eval_dir.parent.name for e in evaluations}) == ["recording1", "recording2"]
    text = report.read_text()
    assert report == out / "report.md" and "## 15 demonstrations, `paper` disturbances" in text
    assert "[1](recording1/report.md), [2](recording2/report.md); training seeds 1000 / 2000." in text
    assert "| 2 | 12.00 | 12.00 |" in text and "| 1 | -1.00 | +0.00 |" in text
    assert "SD from the recording seed 0.71, from the training seed 0.00, left over 0.00 mm" in text


def test_the_study_command_passes_the_training_seeds(monkeypatch, tmp_path):
    from lerobot_tairnn import study

    captured = {}
    monkeypatch.setattr(
        study,
        "run_study",
        lambda *args, **kwargs: captured.update(args=args, kwargs=kwargs) or tmp_path / "report.md",
    )
    study.main(["--demos", "15", "--training_seeds", "1000", "2000", "--output_dir", str(tmp_path)])
    assert captured["args"][0] == tmp_path and captured["args"][1] == [15]
    assert captured["args"][-3] == [1000, 2000]
    assert captured["args"][-2] == {"sarnn": (), "tairnn": ()}
    assert captured["args"][-1] is False  # no constant-query evaluations unless asked
    study.main(
        ["--output_dir", str(tmp_path), "--tairnn_flag=--policy.point_temperature=0.01", "--constant_query"]
    )
    assert captured["args"][-3] is None  # the configs' own seed
    assert captured["args"][-2] == {"sarnn": (), "tairnn": ("--policy.point_temperature=0.01",)}
    assert captured["args"][-1] is True
    assert captured["kwargs"] == {"hide_tool_windows": (), "initial_areas": "random", "recording_seed": None}
    study.main(["--output_dir", str(tmp_path), "--hide_tool_from_step=0", "--initial_areas", "cycle"])
    assert captured["kwargs"] == {
        "hide_tool_windows": (ToolHiddenWindow(0),),
        "initial_areas": "cycle",
        "recording_seed": None,
    }
    study.main(["--output_dir", str(tmp_path), "--recording_seed", "4"])
    assert captured["kwargs"]["recording_seed"] == 4 and captured["args"][4] == 0  # the trials' seed
    monkeypatch.setattr(
        study,
        "run_draws",
        lambda *args, **kwargs: captured.update(draws=(args, kwargs)) or tmp_path / "report.md",
    )
    study.main(["--output_dir", str(tmp_path), "--recording_seeds", "1", "2", "1", "--training_seeds", "7"])
    args, kwargs = captured["draws"]
    assert kwargs["recording_seeds"] == [1, 2] and "recording_seed" not in kwargs and args[11] == [7]
    study.main(["--output_dir", str(tmp_path), "--hide_tool_from_step=0", "--hide_tool_windows", "0", "0-20"])
    assert captured["kwargs"]["hide_tool_windows"] == (ToolHiddenWindow(0), ToolHiddenWindow(0, 20))
    for bad in (
        "--sarnn_flag=--policy.point_temperature=0.01",
        "--hide_tool_from_step=-1",
        "--hide_tool_windows=20-10",
        "--initial_areas=balanced",
        "--recording_seeds=3",  # one draw is --recording_seed's
        "--recording_seeds 1 2 --recording_seed=1",
    ):
        with pytest.raises(SystemExit):  # a usage error, before anything runs
            study.main(["--output_dir", str(tmp_path / "new"), *bad.split(" ")])
    assert not (tmp_path / "new").exists()


def test_pipeline_train_flags_are_checked_against_lerobot_train_before_anything_runs():
    config_path = CONFIGS / "train_tairnn_quick.json"
    given = [("--tairnn_flag", "policy.point_temperature=0.01"), ("--train_flag", "--policy.hidden_dim=32")]
    assert check_train_flags(config_path, given) == (
        "--policy.point_temperature=0.01",
        "--policy.hidden_dim=32",
    )
    assert check_train_flags(config_path, []) == ()
    refused = {
        "--steps=5": "the pipeline sets --steps itself; use the pipeline's --training_steps",
        "--dataset.root=/elsewhere": "the pipeline sets --dataset itself",
        "--policy.type=sarnn": "the pipeline sets --policy.type itself",
        "--policy.detach_attention_targets": "give the value as --tairnn_flag=--policy.detach_attention_targets=",
        "--policy.no_such_field=1": "lerobot-train rejects --tairnn_flag=--policy.no_such_field=1 on top of .*"
        "unrecognized arguments",
        "--policy.point_temperature=warm": "lerobot-train cannot parse --tairnn_flag=--policy.point_temperature"
        "=warm .*Couldn't parse 'warm' into a float",
    }
    for flag, message in refused.items():
        with pytest.raises(ValueError, match=message):
            check_train_flags(config_path, [("--tairnn_flag", flag)])


def test_a_run_with_flags_gets_them_and_is_reused_only_with_the_same_flags(tmp_path):
    config_path = CONFIGS / "train_tairnn_quick.json"
    flags = ("--policy.point_temperature=0.05",)  # the config says 0.01
    data = tmp_path / "data"
    fake_dataset(data, frames=140)
    job = TrainJob("tairnn", data, tmp_path / "train" / "tairnn", config_path, "local/x", extra_args=flags)
    assert job.command()[-1] == "--policy.point_temperature=0.05"
    fake_finished_run(job.train_dir, resolved_train_config(config_path, flags))
    assert job.command() is None
    without = TrainJob("tairnn", data, job.train_dir, config_path, "local/x")
    with pytest.raises(
        ValueError, match=r"policy\.point_temperature: 0\.05 -> 0\.01.*restore the config and flags"
    ):
        without.command()
    assert (job.train_dir / "checkpoints" / "last" / "pretrained_model" / "config.json").is_file()
