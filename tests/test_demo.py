"""`make demo` end to end on a tiny budget: record, stock lerobot-train for both models, evaluate, figures,
report; then a rerun reuses every stage."""

import json
from pathlib import Path
from types import SimpleNamespace

import pytest
from gym_forceps.hashes import code_sha256, constants_sha256, scene_sha256

from lerobot_tairnn.camera_info import write_camera_info
from lerobot_tairnn.demo import (
    StageTimer,
    constant_query_dir_name,
    constant_query_section,
    hidden_tool_dir_name,
    hidden_tool_section,
    main,
    record_dataset,
    stage_table,
    write_report,
)
from lerobot_tairnn.env_config import ToolHiddenWindow
from lerobot_tairnn.evaluate import build_table
from lerobot_tairnn.predictive_rnn import cpu_has_native_bf16
from lerobot_tairnn.record import recorder_sha256
from lerobot_tairnn.training_jobs import checkpoint_path

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def tiny_configs(directory: Path) -> Path:
    """The real quick configs, cut to a few optimiser steps."""
    directory.mkdir()
    for model in ("sarnn", "tairnn"):
        config = json.loads((CONFIGS / f"train_{model}_quick.json").read_text())
        config.update(steps=3, save_freq=3, log_freq=1, batch_size=2, num_workers=0)
        config["policy"]["sequence_length"] = 8
        (directory / f"train_{model}_quick.json").write_text(json.dumps(config))
    return directory


def test_demo_pipeline_writes_the_report_and_reuses_finished_stages(tmp_path):
    out = tmp_path / "demo"
    args = [
        f"--output_dir={out}",
        f"--config_dir={tiny_configs(tmp_path / 'configs')}",
        "--num_episodes=2",
        "--trials_per_area=1",
        "--steps=8",
        "--training_steps=2",  # the tiny configs say 3
        "--levels",
        "paper",
        "--train_flag=--policy.attention_loss_warmup_steps=1",
        "--tairnn_flag",
        "policy.future_pose_horizon=4",  # the config says 30
        "--hide_tool_windows",
        "2-5",
        "--initial_areas=cycle",
        "--recording_seed=7",
    ]
    main(args)
    report = (out / "report.md").read_text()
    assert "Table I" in report and "SARNN" in report and "TAIRNN" in report
    # the recorder got --env.initial_areas=cycle: episodes 0 and 1 start in areas I and II
    episodes = json.loads((out / "data" / "meta" / "camera_info.json").read_text())["recording"]["episodes"]
    assert [e["initial_area"] for e in episodes] == ["I", "II"]
    assert "the episodes start in areas I-V in turn" in report
    # other demonstrations than --seed's, the same trials
    camera_info = json.loads((out / "data" / "meta" / "camera_info.json").read_text())
    assert camera_info["recording"]["seed"] == 7 and "recording seed 7" in report
    assert json.loads((out / "sarnn" / "run_info.json").read_text())["seed"] == 0
    assert (
        "flags beyond the config: `--policy.attention_loss_warmup_steps=1 --policy.future_pose_horizon=4`"
        in report
    )
    assert "Static points" in report  # the attention-spread table of both models
    # TAIRNN once more with its queries blind to the tool, paired by trial with its own evaluation
    assert "Does TAIRNN's attention use the tool's position?" in report and "paired by trial" in report
    ablation = out / "tairnn-constant-query"
    assert json.loads((ablation / "run_info.json").read_text())["policy_overrides"] == {
        "query_position": "constant"
    }
    assert json.loads((ablation / "table1.json").read_text())["overall"]["n"] == 5
    # and all three once more with the tool hidden over steps 2-4, paired by trial with their own evaluations
    assert "With the tool hidden over steps 2-4" in report and "TAIRNN, hidden minus in view" in report
    for name, overrides in (
        ("sarnn", {}),
        ("tairnn", {}),
        ("tairnn-constant-query", {"query_position": "constant"}),
    ):
        run_info = json.loads((out / f"{name}-tool-hidden-2-5" / "run_info.json").read_text())
        window = (run_info["hide_tool_from_step"], run_info["hide_tool_until_step"])
        assert (window, run_info["policy_overrides"]) == ((2, 5), overrides)
    assert json.loads((out / "sarnn" / "run_info.json").read_text())["hide_tool_from_step"] is None
    for model in ("sarnn", "tairnn"):
        table = json.loads((out / model / "table1.json").read_text())
        assert table["model"] == model
        assert set(table["areas"]) == {"I", "II", "III", "IV", "V"}
        assert table["overall"]["n"] == 5
        # the quick presets train with use_amp (switched off where bfloat16 is emulated); the evaluator
        # follows the checkpoint, as lerobot-eval does
        assert json.loads((out / model / "run_info.json").read_text())["use_amp"] is cpu_has_native_bf16()
    for figure in (
        "fig5_trajectories.png",
        "fig6_distance.png",
        "fig7_attention_points.png",
        "fig8_attention_maps.png",
    ):
        assert (out / "figures" / figure).stat().st_size > 1000
    stages = json.loads((out / "stages.json").read_text())
    checkpoint = out / "train" / "tairnn" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors"
    mtime = checkpoint.stat().st_mtime
    main(args)  # everything is done: nothing is redone
    assert checkpoint.stat().st_mtime == mtime
    rerun = json.loads((out / "stages.json").read_text())
    assert all(rerun[name]["status"] == "reused" for name in rerun if name in stages and name != "report")
    trained = json.loads((checkpoint.parent / "train_config.json").read_text())
    assert trained["steps"] == 2
    # the flags reached each model's lerobot-train, and only the model they were given for
    assert trained["policy"]["future_pose_horizon"] == 4
    assert trained["policy"]["attention_loss_warmup_steps"] == 1
    sarnn = json.loads(
        (
            out / "train" / "sarnn" / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
        ).read_text()
    )
    assert (
        sarnn["policy"]["attention_loss_warmup_steps"] == 1 and sarnn["policy"]["future_pose_horizon"] == 30
    )
    # a rerun without a flag the run was trained with stops, naming the setting, and keeps the run
    with pytest.raises(ValueError, match="future_pose_horizon: 4 -> 30"):
        main([a for a in args if a != "policy.future_pose_horizon=4" and a != "--tairnn_flag"])
    assert checkpoint.stat().st_mtime == mtime
    # without the override the configs ask for 3 steps: the finished run is neither reused nor overwritten
    with pytest.raises(ValueError, match="steps"):
        main([a for a in args if not a.startswith("--training_steps")])
    assert checkpoint.stat().st_mtime == mtime


def installed_hashes() -> dict[str, str]:
    return {
        "scene_sha256": scene_sha256(),
        "constants_sha256": constants_sha256(),
        "code_sha256": code_sha256(),
    }


def fake_recording(root: Path, env: dict, recorder: str | None = None, seed: int | None = None) -> Path:
    """A finished 2-episode dataset's info.json and camera_info.json, with these env settings and hashes
    (and the recorder's `--seed`, where given)."""
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text(json.dumps({"total_episodes": 2}))
    recording = {"recorder_sha256": recorder or recorder_sha256()} | ({} if seed is None else {"seed": seed})
    write_camera_info(root, {"env": env, "recording": recording})
    return root


@pytest.mark.parametrize(
    "recorded_scene", ["installed", "other", "other constants", "other code", "other recorder", "unknown"]
)
def test_a_finished_dataset_is_reused_only_when_recorded_on_the_installed_scene(tmp_path, recorded_scene):
    installed = installed_hashes()
    env = {
        "installed": installed,
        "other": {**installed, "scene_sha256": "0" * 64},
        "other constants": {**installed, "constants_sha256": "0" * 64},
        "other code": {**installed, "code_sha256": "0" * 64},
        "unknown": {},
    }
    recorder = "0" * 64 if recorded_scene == "other recorder" else None
    root = fake_recording(tmp_path / "data", env.get(recorded_scene, installed), recorder)
    if recorded_scene == "other":
        with pytest.raises(RuntimeError, match="another version of the forceps scene.*--force"):
            record_dataset(root, 2)
    elif recorded_scene == "other constants":
        with pytest.raises(RuntimeError, match="the simulation constants.*--force"):
            record_dataset(root, 2)
    elif recorded_scene == "other code":
        with pytest.raises(RuntimeError, match="the simulation and expert code.*--force"):
            record_dataset(root, 2)
    elif recorded_scene == "other recorder":
        with pytest.raises(RuntimeError, match=r"the recorder \(lerobot_tairnn/record.py.*--force"):
            record_dataset(root, 2)
    else:  # a dataset from before scene hashes cannot be checked: reused, with a warning
        assert record_dataset(root, 2) == "reused"
    assert (root / "meta" / "info.json").is_file()


def test_a_dataset_is_reused_only_with_the_initial_areas_it_was_recorded_with(tmp_path, monkeypatch):
    from lerobot_tairnn import demo

    root = fake_recording(tmp_path / "data", {**installed_hashes(), "initial_areas": "cycle"})
    assert record_dataset(root, 2, initial_areas="cycle") == "reused"
    commands = []
    monkeypatch.setattr(demo, "run_command", commands.append)
    for episodes in (2, 3):  # neither reused nor completed with other areas
        with pytest.raises(
            RuntimeError, match="recorded with --initial_areas cycle, not random.*--output_dir"
        ):
            record_dataset(root, episodes)
    assert commands == [] and (root / "meta" / "info.json").is_file()
    assert record_dataset(root, 3, initial_areas="cycle") == "completed"  # with the same areas
    assert "--resume=true" in commands[-1] and "--env.initial_areas=cycle" in commands[-1]
    record_dataset(tmp_path / "default", 2)
    assert not any("initial_areas" in arg for arg in commands[-1])  # the recorder's own default


def test_a_dataset_is_reused_and_completed_only_with_the_seed_it_was_recorded_with(tmp_path, monkeypatch):
    from lerobot_tairnn import demo

    root = fake_recording(tmp_path / "data", installed_hashes(), seed=5)
    assert record_dataset(root, 2, seed=5) == "reused"
    commands = []
    monkeypatch.setattr(demo, "run_command", commands.append)
    for episodes in (2, 3):  # neither reused nor completed from another seed's episodes
        with pytest.raises(RuntimeError, match="recorded with --recording_seed 5, not 0.*--recording_seed 5"):
            record_dataset(root, episodes, seed=0)
    assert commands == [] and (root / "meta" / "info.json").is_file()
    assert record_dataset(root, 3, seed=5) == "completed"
    assert "--seed=5" in commands[-1] and "--resume=true" in commands[-1]
    # a dataset that does not say its seed (none of this project's recorders wrote one without) is trusted
    unknown = fake_recording(tmp_path / "unknown", installed_hashes())
    assert record_dataset(unknown, 2, seed=9) == "reused"


def test_the_stage_table_counts_only_the_stages_of_this_invocation():
    # stages.json of an outputs folder made by an older version: two per-model evaluation stages that the
    # current pipeline runs as one
    stages = {
        "record": {"wall_s": 60.0},
        "eval sarnn (paper)": {"wall_s": 70.0},
        "eval tairnn (paper)": {"wall_s": 80.0},
        "eval sarnn + tairnn (paper)": {"wall_s": 90.0},
    }
    table = stage_table(stages, {"record": "reused", "eval sarnn + tairnn (paper)": "ran"})
    assert "eval sarnn (paper)" not in table
    assert "| record | reused | 60.0 |" in table
    assert "**150.0** (2.5 min)" in table


def test_a_completed_stage_adds_its_time_to_the_time_it_took_before(tmp_path, monkeypatch):
    from lerobot_tairnn import demo

    clock = iter([0.0, 600.0, 1000.0, 1030.0, 2000.0, 2001.0, 3000.0, 3200.0])
    monkeypatch.setattr(demo, "time", SimpleNamespace(perf_counter=lambda: next(clock)))
    demo.StageTimer(tmp_path).run("train + eval", lambda: "ran")  # 600 s
    demo.StageTimer(tmp_path).run("train + eval", lambda: "completed")  # an evaluation added: 30 s
    timer = demo.StageTimer(tmp_path)
    timer.run("train + eval", lambda: "reused")  # 1 s, which is not the stage's time
    assert "| train + eval | reused | 630.0 (2 invocations) |" in stage_table(timer.stages, timer.ran)
    timer = demo.StageTimer(tmp_path)
    timer.run("train + eval", lambda: "ran")  # redone from scratch (--force): 200 s
    assert "| train + eval | ran | 200.0 |" in stage_table(timer.stages, timer.ran)


def test_the_training_stage_keeps_the_time_an_earlier_version_recorded_under_its_old_names(tmp_path):
    from lerobot_tairnn import demo

    (tmp_path / "stages.json").write_text(
        json.dumps(
            {
                "train sarnn + tairnn, eval (paper, none, strong)": {"wall_s": 1500.0, "finished": "a"},
                "train sarnn + tairnn, eval (paper, none, strong, paper with the tool hidden from step 0)": {
                    "wall_s": 90.0,
                    "finished": "b",
                },
                "figures": {"wall_s": 7.0},
            }
        )
    )
    timer = demo.StageTimer(tmp_path)
    name = "train sarnn + tairnn, evaluate"
    timer.adopt(name, lambda old: old.startswith("train sarnn + tairnn, eval ("))
    assert timer.stages[name] == {"wall_s": 1590.0, "invocations": 2, "finished": "b"}
    timer.run(name, lambda: "reused")
    assert "| train sarnn + tairnn, evaluate | reused | 1590.0 (2 invocations) |" in stage_table(
        timer.stages, timer.ran
    )
    timer.adopt(name, lambda old: old == "figures")  # an entry of its own is kept
    assert timer.stages[name]["wall_s"] == 1590.0


def test_train_and_evaluate_says_completed_when_it_added_to_finished_runs(monkeypatch):
    from lerobot_tairnn import demo

    for status, expected in (
        (["ran", "ran"], "ran"),
        (["reused", "reused"], "reused"),
        (["reused", "ran"], "completed"),
        ([], "reused"),
    ):
        monkeypatch.setattr(demo, "run_side_by_side", lambda jobs, force, after, s=status: s)
        assert demo.train_and_evaluate([], [], False) == expected


def _table(level: str, distances: list[float]) -> dict:
    trials = [
        {
            "area": "I",
            "seed": seed,
            "trial_index": seed,
            "min_distance_mm": d,
            "steps_to_min": 10,
            "success": d < 10,
        }
        for seed, d in enumerate(distances)
    ]
    return build_table("tairnn", "ckpt", level, trials)


def test_the_hidden_tool_section_pairs_each_model_with_its_evaluation_in_view():
    by_level = {
        ("sarnn", "paper"): _table("paper", [5.0, 12.0]),
        ("tairnn", "paper"): _table("paper", [4.0, 6.0]),
    }
    hidden = {
        ("sarnn", None): _table("paper", [15.0, 22.0]),
        ("tairnn", None): _table("paper", [8.0, 10.0]),
        ("tairnn", "constant"): _table("paper", [9.0, 13.0]),
    }
    text = "\n".join(hidden_tool_section(by_level, hidden, ToolHiddenWindow(0)))
    assert "## With the tool hidden from step 0" in text and "`--env.hide_tool_from_step=0`" in text
    assert (
        "| SARNN | in view | 8.50 ± 4.95 |" in text
        and "| SARNN | hidden from step 0 | 18.50 ± 4.95 |" in text
    )
    assert "| TAIRNN, constant query | hidden from step 0 | 11.00 ± 2.83 |" in text
    assert "- SARNN, hidden minus in view: +10.00 ± 0.00 mm (closer in 0 of 2)." in text
    assert "- TAIRNN minus SARNN, both hidden: -9.50 ± 2.50 mm (closer in 2 of 2)." in text
    assert (
        "- TAIRNN hidden, the constant query minus the paper's: +2.00 ± 1.00 mm (closer in 0 of 2)." in text
    )
    assert hidden_tool_section(by_level, hidden, None) == []
    assert hidden_tool_section(by_level, {}, ToolHiddenWindow(0)) == []
    window = "\n".join(hidden_tool_section(by_level, hidden, ToolHiddenWindow(0, 20)))
    assert (
        "## With the tool hidden over steps 0-19" in window and "| SARNN | hidden over steps 0-19 |" in window
    )
    assert "`--env.hide_tool_from_step=0 --env.hide_tool_until_step=20`" in window
    assert (
        hidden_tool_dir_name("tairnn", ToolHiddenWindow(5), "constant")
        == "tairnn-constant-query-tool-hidden-5"
    )
    assert hidden_tool_dir_name("sarnn", ToolHiddenWindow(0, 20)) == "sarnn-tool-hidden-0-20"


def test_the_report_sets_what_each_window_of_hidden_steps_costs_side_by_side(tmp_path):
    from_start, window = ToolHiddenWindow(0), ToolHiddenWindow(0, 20)

    def save(name: str, distances: list[float]) -> None:
        (tmp_path / name).mkdir()
        (tmp_path / name / "table1.json").write_text(json.dumps(_table("paper", distances)))

    save("sarnn", [5.0, 12.0])
    save("tairnn", [4.0, 6.0])
    save("tairnn-constant-query", [4.0, 8.0])
    save("sarnn-tool-hidden-0", [15.0, 22.0])
    save("tairnn-tool-hidden-0", [8.0, 10.0])
    save("tairnn-constant-query-tool-hidden-0", [9.0, 13.0])
    save("sarnn-tool-hidden-0-20", [4.0, 11.0])  # no TAIRNN evaluations over this window
    for model, seed in (("sarnn", 1000), ("tairnn", 2000)):
        config = checkpoint_path(tmp_path / "train" / model) / "train_config.json"
        config.parent.mkdir(parents=True)
        config.write_text(json.dumps({"seed": seed, "steps": 5, "batch_size": 2}))
    settings = {"num_episodes": 15, "data_root": str(tmp_path / "data"), "trials_per_area": 2, "steps": 100}
    settings |= {"seed": 0, "hide_tool_windows": (from_start, window)}
    text = write_report(tmp_path, StageTimer(tmp_path), settings).read_text()
    assert "## With the tool hidden from step 0" in text and "## With the tool hidden over steps 0-19" in text
    costs = text.split("## What each window of hidden steps costs")[1].split("\n## ")[0]
    assert "| Model | Demos | Training seed | Hidden from step 0 | Hidden over steps 0-19 |" in costs
    assert (
        "| SARNN | 15 | 1000 | +10.00 ± 0.00 mm (closer in 0 of 2) | -1.00 ± 0.00 mm (closer in 2 of 2) |"
        in costs
    )
    assert "| TAIRNN | 15 | 2000 | +4.00 ± 0.00 mm (closer in 0 of 2) | — |" in costs
    # the constant query hidden, against its own evaluation in view
    assert "| TAIRNN, constant query | 15 | 2000 | +5.00 ± 0.00 mm (closer in 0 of 2) | — |" in costs
    assert "over the training seeds" not in costs  # one run per model
    settings["hide_tool_windows"] = (from_start,)
    assert "## What each window" not in write_report(tmp_path, StageTimer(tmp_path), settings).read_text()


def test_the_constant_query_section_pairs_each_level_with_tairnns_own_evaluation():
    by_level = {
        ("tairnn", "paper"): _table("paper", [5.0, 12.0]),
        ("tairnn", "strong"): _table("strong", [8.0, 20.0]),
    }
    constant = {"paper": _table("paper", [5.0, 12.0]), "strong": _table("strong", [14.0, 30.0])}
    constant["none"] = _table("none", [1.0, 2.0])  # no evaluation of TAIRNN itself to pair it with
    lines = constant_query_section(by_level, constant)
    text = "\n".join(lines)
    assert "| paper | constant | 8.50 ± 4.95 |" in text and "| strong | constant | 22.00 ± 11.31 |" in text
    assert "- `paper`: +0.00 ± 0.00 mm (closer in 0 of 2); 2 of 2 trials within 0.01 mm" in text
    assert "- `strong`: +8.00 ± 2.00 mm (closer in 0 of 2); 0 of 2 trials" in text
    assert "| none |" not in text
    assert constant_query_section(by_level, {}) == []
    assert [constant_query_dir_name(lv) for lv in ("paper", "none", "strong")] == [
        "tairnn-constant-query",
        "tairnn-constant-query-none",
        "tairnn-constant-query-strong",
    ]
