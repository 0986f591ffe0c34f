"""The evaluator: trial statistics with known answers, the table1 layouts, the CLI's checks and the
batched trial loop on the real env with a scripted stand-in policy (1 trial per area, few steps)."""

import json
import re
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from lerobot_tairnn import evaluate, trial_stats
from lerobot_tairnn.trial_stats import AREAS


class ScriptedMover:
    """Stand-in policy with the sarnn/tairnn eval contract: `reset()`, `select_action(batch) -> (B, 7)` and
    `last_attention = {"points": (B, k, 2) in [0, 1], "maps": (B, k, Hm, Wm) summing to 1}`.

    It moves the tool tip by a fixed offset per step and keeps the orientation.
    """

    def __init__(self, k: int = 6, delta=(0.0, 0.004, -0.003), map_hw=(8, 8)):
        self.k, self.delta, self.map_hw = k, torch.tensor(delta), map_hw
        self.last_attention = None
        self.resets = 0
        self.batch_sizes = []
        self.autocast = set()

    def reset(self):
        self.resets += 1

    def select_action(self, batch):
        state = batch["observation.state"]
        assert batch["observation.image"].shape[1:] == (3, 64, 64)
        b = state.shape[0]
        self.batch_sizes.append(b)
        self.autocast.add(torch.is_autocast_enabled("cpu"))
        action = state.clone()
        action[:, :3] += self.delta
        maps = torch.rand(b, self.k, *self.map_hw)
        maps = maps / maps.sum(dim=(-1, -2), keepdim=True)
        self.last_attention = {"points": torch.rand(b, self.k, 2), "maps": maps}
        return action


def _trial(area, min_d, steps, success):
    return {"area": area, "min_distance_mm": min_d, "steps_to_min": steps, "success": success}


# ------------------------------------------------------------------------------------------- statistics


def test_trial_metrics_known_answers():
    m = trial_stats.trial_metrics([50.0, 30.0, 8.0, 8.0, 20.0])
    assert m == {"min_distance_mm": 8.0, "steps_to_min": 2, "success": True}
    m = trial_stats.trial_metrics([40.0, 45.0, 50.0])
    assert m == {"min_distance_mm": 40.0, "steps_to_min": 0, "success": False}
    assert trial_stats.trial_metrics([12.0, 10.0])["success"]  # 10 mm counts as within
    with pytest.raises(ValueError):
        trial_stats.trial_metrics([])


def test_mean_sd_is_sample_sd():
    assert trial_stats.mean_sd([1.0, 2.0, 3.0]) == {"mean": 2.0, "sd": 1.0}
    assert trial_stats.mean_sd([7.5]) == {"mean": 7.5, "sd": 0.0}
    s = trial_stats.mean_sd([10.0, 12.0, 17.0, 9.0])
    assert s["mean"] == pytest.approx(12.0)
    assert s["sd"] == pytest.approx(np.sqrt((4 + 0 + 25 + 9) / 3))


def test_summarize_by_area():
    trials = [
        _trial("I", 8.0, 20, True),
        _trial("I", 12.0, 22, False),
        _trial("I", 10.0, 24, True),
        _trial("III", 30.0, 5, False),
    ]
    per_area, overall = trial_stats.summarize_by_area(trials)
    assert list(per_area) == ["I", "III"]
    assert per_area["I"]["min_distance_mm"] == {"mean": 10.0, "sd": 2.0}
    assert per_area["I"]["steps_to_min"] == {"mean": 22.0, "sd": 2.0}
    assert per_area["I"]["success_rate"] == pytest.approx(2 / 3)
    assert per_area["I"]["n"] == 3
    assert per_area["III"]["min_distance_mm"]["sd"] == 0.0
    assert overall["n"] == 4
    assert overall["min_distance_mm"]["mean"] == pytest.approx(15.0)
    assert overall["success_rate"] == 0.5


def test_attention_follows_tells_a_sphere_point_from_a_tool_point():
    # Point 0 sits on the sphere (half scale plus an offset), point 1 on the tool tip, point 2 never moves.
    rng = np.random.default_rng(0)
    trials = []
    for _ in range(40):
        sphere = rng.uniform(0.2, 0.8, size=2)
        tool = rng.uniform(0.1, 0.9, size=(5, 2))
        points = [[0.5 * sphere + 0.1, tip, [0.0, 0.5]] for tip in tool]
        trials.append(
            {
                "attention_points": points,
                "sphere_image_xy": sphere.tolist(),
                "tool_tip_image_xy": tool.tolist(),
            }
        )
    follows = trial_stats.attention_follows(trials)
    assert follows["sphere_r2"][0] == pytest.approx(1.0)
    assert follows["tool_r2"][1] == pytest.approx(1.0)
    assert follows["sphere_r2"][1] < 0.5 and follows["tool_r2"][0] < 0.5
    assert follows["sphere_r2"][2] == 0.0 and follows["tool_r2"][2] == 0.0
    assert (follows["sphere_points"], follows["tool_points"]) == (1, 1)
    assert trial_stats.attention_follows([{"attention_points": [[[0, 0]]]}]) is None
    table = {
        **evaluate.build_table("sarnn", "ckpt", "paper", [_trial("I", 5.0, 3, True)]),
        "attention_follows": follows,
    }
    assert "follow the sphere (R² >= 0.5): 1 (R² 1.00" in trial_stats.table1_markdown(table)


def test_attention_spread_finds_the_points_that_never_move():
    # Point 0 sits on the image border in every trial; point 1 starts where the (trial's) sphere is and
    # moves by 0.1 between the two steps of each trial.
    trials = [
        {"attention_points": [[[0.0, 0.5], [x, 0.5]], [[0.0, 0.5], [x + 0.1, 0.5]]]} for x in (0.2, 0.4, 0.6)
    ]
    spread = trial_stats.attention_spread(trials)
    assert spread["spread_across_trials"][0] == 0.0
    assert spread["spread_across_trials"][1] == pytest.approx(np.std([0.2, 0.4, 0.6]) / 2, abs=1e-4)
    assert spread["motion_in_trial"] == pytest.approx([0.0, 0.05 / 2], abs=1e-4)
    assert spread["static_points"] == 1
    assert trial_stats.attention_spread([{"attention_points": None}]) is None
    table = {
        **evaluate.build_table("sarnn", "ckpt", "paper", [_trial("I", 5.0, 3, True)]),
        "attention": spread,
    }
    assert "1 of 2 static" in trial_stats.table1_markdown(table)


def _overall(distance, success, steps):
    return {
        "overall": {
            "min_distance_mm": {"mean": distance, "sd": 1.0},
            "steps_to_min": {"mean": steps, "sd": 1.0},
            "success_rate": success,
            "n": 50,
        }
    }


def test_over_training_seeds_pools_runs_and_pairs_them_by_seed():
    runs = [
        {"model": "sarnn", "seed": 1, "table": _overall(10.0, 0.5, 40)},
        {"model": "sarnn", "seed": 2, "table": _overall(14.0, 0.3, 50)},
        {"model": "tairnn", "seed": 2, "table": _overall(11.0, 0.6, 30)},
        {"model": "tairnn", "seed": 1, "table": _overall(13.0, 0.4, 20)},
        {"model": "tairnn", "seed": 3, "table": _overall(15.0, 0.2, 40)},  # no SARNN partner
    ]
    pooled = trial_stats.over_training_seeds(runs)
    sarnn, tairnn = pooled["models"]["sarnn"], pooled["models"]["tairnn"]
    assert sarnn["runs"] == 2 and tairnn["runs"] == 3
    assert sarnn["min_distance_mm"] == pytest.approx({"mean": 12.0, "sd": np.sqrt(8.0)})
    assert tairnn["success_rate"]["mean"] == pytest.approx(0.4)
    assert tairnn["steps_to_min"] == pytest.approx({"mean": 30.0, "sd": 10.0})
    diff = pooled["difference"]
    # per-seed TAIRNN - SARNN: seed 1 +3, seed 2 -3 -> mean 0, SD sqrt(18), SE 3
    assert diff["models"] == ["sarnn", "tairnn"] and diff["seeds"] == [1, 2]
    assert diff["mean"] == pytest.approx(0.0) and diff["se"] == pytest.approx(3.0)
    assert trial_stats.over_training_seeds(runs[:2])["difference"] is None  # one model
    twice = [*runs, {"model": "sarnn", "seed": 1, "table": _overall(30.0, 0.0, 90)}]
    assert trial_stats.over_training_seeds(twice)["difference"]["seeds"] == [2]  # seed 1 is ambiguous


def test_seed_table_script_reads_the_seed_from_each_checkpoint(load_script, tmp_path, capsys, monkeypatch):
    import sys

    seed_table = load_script("seed_table")
    dirs = []
    for model, seed, distance in (("sarnn", 1000, 9.0), ("tairnn", 1000, 12.0), ("tairnn", 2000, 10.0)):
        checkpoint = f"train/{model}-{seed}/pretrained_model"  # relative, as make study writes it
        (tmp_path / checkpoint).mkdir(parents=True)
        (tmp_path / checkpoint / "train_config.json").write_text(json.dumps({"seed": seed}))
        eval_dir = tmp_path / "evals" / f"{model}-{seed}"
        eval_dir.mkdir(parents=True)
        table = {
            "model": model,
            "checkpoint": checkpoint,
            "distractors": "paper",
            **_overall(distance, 0.5, 40),
        }
        (eval_dir / "table1.json").write_text(json.dumps(table))
        dirs.append(str(eval_dir))
    monkeypatch.chdir(tmp_path / "evals")
    monkeypatch.setattr(sys, "argv", ["seed_table.py", *dirs])
    seed_table.main()
    out = capsys.readouterr().out
    assert "| tairnn | 2000 | 10.00 ± 1.00 | 50 % | 40.0 |" in out
    assert "**tairnn, mean ± SD over 2 runs** | | **11.00 ± 1.41**" in out
    assert "over training seeds [1000]: +3.00" in out
    with pytest.raises(SystemExit, match="number of demonstrations"):  # no datasets to count
        monkeypatch.setattr(sys, "argv", ["seed_table.py", *dirs, "--figure", str(tmp_path / "eff.png")])
        seed_table.main()

    for seed, demos in ((1000, 15), (2000, 45)):  # the runs' datasets, as train_config.json names them
        (tmp_path / f"data{demos}" / "meta").mkdir(parents=True)
        (tmp_path / f"data{demos}" / "meta" / "info.json").write_text(json.dumps({"total_episodes": demos}))
        for model in ("sarnn", "tairnn"):
            config = tmp_path / f"train/{model}-{seed}/pretrained_model/train_config.json"
            if config.exists():
                config.write_text(json.dumps({"seed": seed, "dataset": {"root": f"data{demos}"}}))
    seed_table.main()
    out = capsys.readouterr().out
    assert "15 demonstrations:" in out and "45 demonstrations:" in out
    assert "**tairnn, mean ± SD over 1 run** | | **10.00 ± 0.00**" in out  # pooled per count, not across
    assert (tmp_path / "eff.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(SystemExit, match="no table1.json"):
        monkeypatch.setattr(sys, "argv", ["seed_table.py", str(tmp_path)])
        seed_table.main()


def test_seed_table_script_pairs_runs_by_their_recording_seed(load_script, tmp_path, capsys, monkeypatch):
    import sys

    from lerobot_tairnn.camera_info import write_camera_info

    seed_table = load_script("seed_table")
    dirs = []
    results = (("sarnn", 1, 9.0), ("tairnn", 1, 12.0), ("sarnn", 2, 11.0), ("tairnn", 2, 10.0))
    for model, recording, distance in results:  # one training seed, two recordings of 15 episodes
        data = tmp_path / f"study-r{recording}" / "data"
        if not data.exists():
            (data / "meta").mkdir(parents=True)
            (data / "meta" / "info.json").write_text(json.dumps({"total_episodes": 15}))
            write_camera_info(data, {"env": {}, "recording": {"seed": recording}})
        checkpoint = tmp_path / f"study-r{recording}" / "train" / model
        checkpoint.mkdir(parents=True)
        config = {"seed": 1000, "dataset": {"root": str(data)}}
        (checkpoint / "train_config.json").write_text(json.dumps(config))
        eval_dir = tmp_path / f"study-r{recording}" / f"{model}-15demos-paper"
        eval_dir.mkdir()
        table = {"model": model, "checkpoint": str(checkpoint), "distractors": "paper"}
        (eval_dir / "table1.json").write_text(json.dumps(table | _overall(distance, 0.5, 40)))
        dirs.append(str(eval_dir))
    monkeypatch.setattr(sys, "argv", ["seed_table.py", "--pair_by", "recording", *dirs])
    seed_table.main()
    out = capsys.readouterr().out
    assert (
        "| Model | Recording seed | Min. distance [mm] | Success | Steps to min. | (training seed) |" in out
    )
    assert "| tairnn | 2 | 10.00 ± 1.00 | 50 % | 40.0 | 1000 |" in out
    assert "over recording seeds [1, 2]: +1.00 ± 2.00" in out  # +3 and -1
    monkeypatch.setattr(sys, "argv", ["seed_table.py", *dirs])  # by training seed, the runs do not pair
    seed_table.main()
    out = capsys.readouterr().out
    assert "| tairnn | 1000 | 12.00 ± 1.00 | 50 % | 40.0 | 1 |" in out and "over training seeds" not in out


def test_variance_components_split_a_grid_into_its_two_factors_and_the_rest():
    a, b, d = (0.0, 2.0, 4.0), (0.0, 3.0), 1.0  # row effects (SD 2), column effects, an interaction of +-d
    e = ((d, -d), (-d, d), (0.0, 0.0))
    cells = {(r, 1000 * (c + 1)): a[r] + b[c] + e[r][c] for r in range(3) for c in range(2)}
    cells[(3, 1000)] = 50.0  # a recording with one training seed, and a training seed with one recording:
    cells[(0, 5000)] = 50.0  # outside the complete grid, so left out of the split
    assert trial_stats.complete_grid(cells) == ([0, 1, 2], [1000, 2000])
    split = trial_stats.variance_components(cells)
    # MS_rows = 2 * 8 / 2 = 8, MS_columns = 3 * 4.5 = 13.5, MS_e = 4 d^2 / 2 = 2
    assert split["mean"] == pytest.approx(3.5)
    assert split["sd_rows"] == pytest.approx(np.sqrt((8 - 2) / 2))
    assert split["sd_columns"] == pytest.approx(np.sqrt((13.5 - 2) / 3))
    assert split["sd_residual"] == pytest.approx(np.sqrt(2))
    assert split["se"] == pytest.approx(np.sqrt(3 / 3 + (11.5 / 3) / 2 + 2 / 6))
    additive = {(r, c): 10.0 * r + c for r in range(2) for c in range(3)}  # no interaction, no row noise left
    split = trial_stats.variance_components(additive)
    assert split["sd_residual"] == pytest.approx(0, abs=1e-9) and split["sd_rows"] == pytest.approx(
        np.sqrt(50)
    )
    assert trial_stats.variance_components({(0, 0): 1.0, (0, 1): 2.0, (1, 0): 3.0}) is None  # no 2 x 2


def test_seed_table_script_splits_a_grid_of_recording_and_training_seeds(
    load_script, tmp_path, capsys, monkeypatch
):
    import sys

    from lerobot_tairnn.camera_info import write_camera_info

    seed_table = load_script("seed_table")
    dirs = []
    for recording in (1, 2):
        data = tmp_path / f"rs{recording}" / "data"
        (data / "meta").mkdir(parents=True)
        (data / "meta" / "info.json").write_text(json.dumps({"total_episodes": 15}))
        write_camera_info(data, {"env": {}, "recording": {"seed": recording}})
        for training in (1000, 2000):
            for model, distance in (("sarnn", 10.0 + recording), ("tairnn", 9.0 + training / 1000)):
                run = tmp_path / f"rs{recording}" / f"{model}-{training}"
                (run / "train").mkdir(parents=True)
                config = {"seed": training, "dataset": {"root": str(data)}}
                (run / "train" / "train_config.json").write_text(json.dumps(config))
                table = {"model": model, "checkpoint": str(run / "train"), "distractors": "paper"}
                (run / "table1.json").write_text(json.dumps(table | _overall(distance, 0.5, 40)))
                dirs.append(str(run))
    monkeypatch.setattr(sys, "argv", ["seed_table.py", "--pair_by", "both", *dirs])
    seed_table.main()
    out = capsys.readouterr().out
    assert "| Recording seed | 1000 | 2000 |" in out
    assert "TAIRNN - SARNN, mean min. distance [mm] per recording seed (rows)" in out  # named as in Table I
    assert "| 2 | 12.00 | 12.00 |" in out  # sarnn moves with the recording only
    assert "| 1 | -1.00 | +0.00 |" in out  # tairnn - sarnn
    assert (
        "Over recording seeds 1 / 2 x training seeds 1000 / 2000: mean 11.50 ± 0.50 mm (SE); SD from the "
        "recording seed 0.71, from the training seed 0.00, left over 0.00 mm"
    ) in out
    assert "from the recording seed 0.00, from the training seed 0.71" in out  # tairnn: the training seed
    assert "Success over the same grid: mean 50.0 ± 0.0 % (SE); SD from the recording" in out
    assert "1000 / 2000: mean -1.00 ± 0.71 mm (SE)" in out  # the difference's, signed
    monkeypatch.setattr(sys, "argv", ["seed_table.py", "--pair_by", "both", *dirs, dirs[-1]])
    seed_table.main()  # the same run twice: which to count is not for the table to guess
    out = capsys.readouterr().out
    assert "| 2 | 12.00 | 12.00 |" in out and "| 2 | 10.00 | — |" in out
    assert "Left out (a seed not found, or a second run with the same seeds): tairnn (2, 2000)" in out


def test_closest_approach_finds_where_the_tool_first_rests(load_script):
    closest_approach = load_script("closest_approach")
    sphere = np.array([0.0, 0.1, 0.0])

    def trial(speeds_mm):  # the tool moves along +y towards the sphere, from 60 mm short of it
        y = 0.04 + np.cumsum(speeds_mm) / 1000
        tips = [[0.0, v, 0.0] for v in y]
        distance = [abs(0.1 - v) * 1000 for v in y]
        best = int(np.argmin(distance))
        return {
            "area": "II",
            "initial_tool_tip_m": [0.0, 0.04, 0.0],
            "tool_tip_m": tips,
            "distance_mm": distance,
            "min_distance_mm": distance[best],
            "steps_to_min": best + 1,
            "sphere_position_m": sphere.tolist(),
            "tool_in_view": [True] * len(tips),
        }

    # Slow steps at the start do not count as rest; 2 mm a step up to step 20 leaves the tool 29.5 mm short,
    # and the 3-step average first falls under 0.6 mm at step 22.
    stops_short = trial([0.1] * 5 + [2.0] * 15 + [0.0] * 80)
    assert closest_approach.first_rest(stops_short) == (22, pytest.approx(29.5))
    reaches = trial([0.5] * 4 + [1.0] * 96)  # at the sphere at step 62, and on past it without resting
    assert closest_approach.first_rest(reaches) == (100, pytest.approx(38.0))
    summary = closest_approach.closest_offsets([stops_short, reaches])["II"]
    assert summary["first_rest_step"] == pytest.approx(61.0)
    assert summary["distance_at_first_rest_mm"] == pytest.approx((29.5 + 38.0) / 2)
    assert summary["offset_mm"][1] == pytest.approx(-29.5 / 2, abs=1e-6)


def test_paired_by_trial_matches_trials_by_their_seed():
    first = {"trials": [{"seed": s, "min_distance_mm": d} for s, d in ((1, 10.0), (2, 20.0), (3, 5.0))]}
    # listed in another order, with one trial the first evaluation lacks
    second = {
        "trials": [{"seed": s, "min_distance_mm": d} for s, d in ((3, 5.0), (2, 14.0), (1, 7.0), (9, 1.0))]
    }
    paired = trial_stats.paired_by_trial(first, second)
    assert paired["n"] == 3 and paired["closer"] == 2 and paired["same"] == 1
    assert paired["mean"] == pytest.approx(-3.0)
    assert paired["se"] == pytest.approx(np.std([-3.0, -6.0, 0.0], ddof=1) / np.sqrt(3))
    assert trial_stats.format_paired(paired) == f"-3.00 ± {paired['se']:.2f} mm (closer in 2 of 3)"
    assert trial_stats.paired_by_trial(first, {"trials": [{"seed": 9, "min_distance_mm": 1.0}]}) is None


def test_differences_that_round_to_zero_print_without_a_minus_sign():
    # equal trials but for float noise, as a checkpoint evaluated twice with an inert override gives
    first = {"trials": [{"seed": s, "min_distance_mm": 10.0} for s in (1, 2)]}
    second = {"trials": [{"seed": s, "min_distance_mm": 10.0 - 1e-9} for s in (1, 2)]}
    assert trial_stats.format_paired(trial_stats.paired_by_trial(first, second)).startswith("+0.00 ± 0.00")
    assert trial_stats.format_difference({"mean": -0.004, "se": 0.1}) == "+0.00 ± 0.10"
    assert trial_stats.format_difference({"mean": -0.006, "se": float("nan")}) == "-0.01"


def test_trial_seeds_are_model_independent_and_distinct():
    a = evaluate.trial_specs(3, seed=0)
    b = evaluate.trial_specs(3, seed=0)
    assert [(s.area, s.trial_index, s.seed) for s in a] == [(s.area, s.trial_index, s.seed) for s in b]
    assert len({s.seed for s in a}) == 15
    assert [s.area for s in a[:5]] == list(AREAS)  # round by round
    assert {s.seed for s in evaluate.trial_specs(3, seed=1)}.isdisjoint({s.seed for s in a})


# ------------------------------------------------------------------------------------------------- layout


def _synthetic_table():
    rng = np.random.default_rng(0)
    trials = [
        {
            **_trial(area, float(rng.uniform(5, 30)), int(rng.integers(0, 100)), bool(rng.integers(2))),
            "trial_index": r,
            "seed": r,
        }
        for area in AREAS
        for r in range(3)
    ]
    return evaluate.build_table("tairnn", "ckpt/path", "paper", trials)


def test_table1_json_layout(tmp_path):
    evaluate.write_outputs(_synthetic_table(), tmp_path)
    table = json.loads((tmp_path / "table1.json").read_text())
    assert list(table) == [
        "model", "checkpoint", "distractors", "hide_tool_from_step", "hide_tool_until_step", "areas",
        "overall", "attention", "attention_follows", "trials",
    ]  # fmt: skip
    assert table["hide_tool_from_step"] is None and table["hide_tool_until_step"] is None
    assert table["model"] == "tairnn" and table["distractors"] == "paper"
    assert list(table["areas"]) == list(AREAS)
    for summary in [*table["areas"].values(), table["overall"]]:
        assert list(summary) == ["min_distance_mm", "steps_to_min", "success_rate", "n"]
        assert set(summary["min_distance_mm"]) == {"mean", "sd"}
        assert set(summary["steps_to_min"]) == {"mean", "sd"}
    assert table["areas"]["II"]["n"] == 3 and table["overall"]["n"] == 15
    assert len(table["trials"]) == 15


def test_table1_md_layout(tmp_path):
    table = _synthetic_table()
    evaluate.write_outputs(table, tmp_path)
    lines = (tmp_path / "table1.md").read_text().splitlines()
    header = next(line for line in lines if line.startswith("| Metric"))
    assert [c.strip() for c in header.strip("|").split("|")] == ["Metric", *AREAS, "Overall"]
    rows = {
        line.split("|")[1].strip(): line for line in lines if line.startswith("| ") and "Metric" not in line
    }
    assert set(rows) == {
        "Minimum Distance to Target [mm]",
        "Steps to Minimum Distance",
        "Success rate (< 10 mm at any step)",
    }
    overall = table["overall"]["min_distance_mm"]
    assert f"{overall['mean']:.2f} ± {overall['sd']:.2f}" in rows["Minimum Distance to Target [mm]"]
    assert "n=3 trials per area" in lines[-1]


# ------------------------------------------------------------------------------------------ checkpoints


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(evaluate.CheckpointError, match="does not exist"):
        evaluate.resolve_checkpoint(str(tmp_path / "nope" / "pretrained_model"))
    (tmp_path / "run" / "checkpoints" / "last" / "pretrained_model").mkdir(parents=True)
    with pytest.raises(evaluate.CheckpointError, match="Did you mean"):
        evaluate.resolve_checkpoint(str(tmp_path / "run"))
    with pytest.raises(evaluate.CheckpointError, match="required"):
        evaluate.resolve_checkpoint(None)
    assert evaluate.resolve_checkpoint("someone/tairnn-forceps") == "someone/tairnn-forceps"
    with pytest.raises(SystemExit, match="does not exist"):
        evaluate.main([f"--policy.path={tmp_path / 'missing'}", f"--output_dir={tmp_path / 'out'}"])
    # Bad settings are one line naming the flag, before any checkpoint is looked for.
    for flags, message in (
        ([], "--output_dir is required"),
        (["--output_dir=o", "--env.distractors=heavy"], "--env.distractors must be one of"),
        (
            ["--output_dir=o", "--env.hide_tool_from_step=-1"],
            "--env.hide_tool_from_step must be a control step",
        ),
        (["--output_dir=o", "--eval.trials_per_area=many"], "`eval.trials_per_area`: Couldn't parse 'many'"),
    ):
        with pytest.raises(SystemExit, match=f"^lerobot-tairnn-eval: {re.escape(message)}"):
            evaluate.main([f"--policy.path={tmp_path / 'missing'}", *flags])


def test_feature_mismatch_names_the_feature():
    from lerobot.configs import FeatureType, PolicyFeature

    def cfg(inputs, action_dim=7):
        return SimpleNamespace(
            input_features=inputs,
            output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(action_dim,))},
        )

    image = PolicyFeature(type=FeatureType.VISUAL, shape=(3, 64, 64))
    state = PolicyFeature(type=FeatureType.STATE, shape=(7,))
    good = cfg({"observation.image": image, "observation.state": state})
    shape = evaluate.env_shape_from_config(good)
    assert shape == {"height": 64, "width": 64, "action_dim": 7}
    evaluate.check_features(good, evaluate.env_policy_features(**shape))

    top = cfg({"observation.images.top": image, "observation.state": state})
    with pytest.raises(evaluate.CheckpointError, match="observation.images.top"):
        evaluate.env_shape_from_config(top)
    wide_state = cfg(
        {"observation.image": image, "observation.state": PolicyFeature(FeatureType.STATE, (9,))}
    )
    with pytest.raises(evaluate.CheckpointError, match="observation.state.*\\(9,\\)"):
        evaluate.check_features(wide_state, evaluate.env_policy_features(**shape))
    extra = cfg(
        {
            "observation.image": image,
            "observation.state": state,
            "observation.environment_state": PolicyFeature(FeatureType.ENV, (3,)),
        }
    )
    with pytest.raises(evaluate.CheckpointError, match="observation.environment_state"):
        evaluate.check_features(extra, evaluate.env_policy_features(**shape))
    with pytest.raises(evaluate.CheckpointError, match="action"):
        evaluate.env_shape_from_config(cfg({"observation.image": image}, action_dim=14))


def test_cli_flags_parse():
    import draccus

    cfg = draccus.parse(
        evaluate.ForcepsEvalConfig,
        args=[
            "--policy.path=x",
            "--output_dir=o",
            "--eval.trials_per_area=2",
            "--env.distractors=strong",
            "--env.steps=7",
            "--seed=3",
            "--save_frames=true",
            "--policy.device=cpu",
            "--policy.use_amp=false",
        ],
    )
    assert cfg.policy.use_amp is False
    assert draccus.parse(evaluate.ForcepsEvalConfig, args=["--policy.path=x"]).policy.use_amp is None
    assert (cfg.policy.path, cfg.eval.trials_per_area, cfg.env.distractors) == ("x", 2, "strong")
    assert (cfg.env.steps, cfg.seed, cfg.save_frames, str(cfg.output_dir)) == (7, 3, True, "o")


# ---------------------------------------------------------------------------------------- trial loop


def test_evaluator_loop_on_real_env(tmp_path):
    policy = ScriptedMover()
    steps = 6
    table = evaluate.evaluate_policy(
        policy,
        tmp_path,
        model="sarnn",
        checkpoint="stand-in",
        distractors="paper",
        steps=steps,
        trials_per_area=1,
        seed=0,
        batch_size=5,
        save_frames=True,
        progress=False,
    )
    assert policy.resets == 1 and set(policy.batch_sizes) == {5} and len(policy.batch_sizes) == steps
    assert policy.autocast == {False}
    saved = json.loads((tmp_path / "table1.json").read_text())
    assert saved["model"] == "sarnn" and saved["checkpoint"] == "stand-in"
    assert [t["area"] for t in saved["trials"]] == list(AREAS)
    assert all(saved["areas"][a]["n"] == 1 and saved["areas"][a]["min_distance_mm"]["sd"] == 0 for a in AREAS)
    for trial in table["trials"]:
        assert np.asarray(trial["tool_tip_m"]).shape == (steps, 3)
        assert len(trial["distance_mm"]) == steps and len(trial["tool_in_view"]) == steps
        assert np.asarray(trial["attention_points"]).shape == (steps, 6, 2)
        assert len(trial["sphere_position_m"]) == 3
        # the sphere and the tool tip are seen in the frame during the approach
        assert 0 < trial["sphere_image_xy"][0] < 1 and 0 < trial["sphere_image_xy"][1] < 1
        assert np.asarray(trial["tool_tip_image_xy"]).shape == (steps, 2)
        # the curve-based metrics agree with the env's own bookkeeping
        assert trial["min_distance_mm"] == pytest.approx(trial["env_min_distance_mm"], abs=1e-3)
        assert trial["steps_to_min"] == trial["env_steps_to_min_distance"]
        curve = [trial["initial_distance_mm"], *trial["distance_mm"]]
        assert trial["min_distance_mm"] == pytest.approx(min(curve), abs=1e-3)
    # same seed -> same initial conditions, whatever the model
    still = ScriptedMover(delta=(0.0, 0.0, 0.0))
    again = evaluate.evaluate_policy(
        still,
        tmp_path / "other",
        model="tairnn",
        checkpoint="x",
        steps=2,
        trials_per_area=1,
        seed=0,
        use_amp=True,
        progress=False,
    )
    assert still.autocast == {True}  # a use_amp checkpoint runs under autocast, as in lerobot-eval
    assert json.loads((tmp_path / "other" / "run_info.json").read_text())["use_amp"] is True
    for a, b in zip(table["trials"], again["trials"], strict=True):
        assert a["seed"] == b["seed"] and a["sphere_position_m"] == b["sphere_position_m"]
        assert a["initial_tool_tip_m"] == b["initial_tool_tip_m"]
    for area in AREAS:
        with np.load(tmp_path / "frames" / f"{area}.npz", allow_pickle=False) as npz:
            assert npz["frames"].shape == (steps, 64, 64, 3) and npz["frames"].dtype == np.uint8
            assert npz["attention_maps"].shape == (steps, 6, 8, 8)
            assert npz["attention_points"].shape == (steps, 6, 2)
            assert npz["tool_tip_m"].shape == (steps + 1, 3)
            assert str(npz["area"]) == area
    info = json.loads((tmp_path / "run_info.json").read_text())
    assert info["trials_per_s"] > 0


def test_an_evaluation_with_the_tool_hidden_says_so_and_its_frames_show_no_tool(tmp_path, steel_grey_pixels):
    import draccus

    evaluate.evaluate_policy(
        ScriptedMover(),
        tmp_path,
        model="tairnn",
        checkpoint="stand-in",
        steps=3,
        trials_per_area=1,
        save_frames=True,
        progress=False,
        hide_tool_from_step=1,
    )
    table = json.loads((tmp_path / "table1.json").read_text())
    assert table["hide_tool_from_step"] == 1
    assert json.loads((tmp_path / "run_info.json").read_text())["hide_tool_from_step"] == 1
    assert "tool hidden from step 1" in (tmp_path / "table1.md").read_text()
    # Frame t is what the policy saw before action t: the reset frame shows the tool, the later ones do not.
    with np.load(tmp_path / "frames" / "I.npz", allow_pickle=False) as npz:
        grey = [steel_grey_pixels(frame) for frame in npz["frames"]]
    assert grey[0] > 50 and max(grey[1:]) < 15
    assert all(len(t["distance_mm"]) == 3 for t in table["trials"])
    cfg = draccus.parse(evaluate.ForcepsEvalConfig, args=["--policy.path=x", "--env.hide_tool_from_step=0"])
    assert cfg.env.hide_tool_from_step == 0
    with pytest.raises(ValueError, match="hide_tool_from_step"):
        evaluate.evaluate_checkpoint(
            draccus.parse(evaluate.ForcepsEvalConfig, args=["--output_dir=o", "--env.hide_tool_from_step=-2"])
        )


def test_an_evaluation_with_the_tool_hidden_over_a_window_shows_it_again_after(tmp_path, steel_grey_pixels):
    import draccus

    cfg = draccus.parse(
        evaluate.ForcepsEvalConfig,
        args=[
            "--policy.path=x",
            f"--output_dir={tmp_path}",
            "--env.hide_tool_from_step=1",
            "--env.hide_tool_until_step=3",
        ],
    )
    evaluate.evaluate_policy(
        ScriptedMover(),
        tmp_path,
        model="tairnn",
        checkpoint="stand-in",
        steps=4,
        trials_per_area=1,
        save_frames=True,
        progress=False,
        hide_tool_from_step=cfg.env.hide_tool_from_step,
        hide_tool_until_step=cfg.env.hide_tool_until_step,
    )
    table = json.loads((tmp_path / "table1.json").read_text())
    assert (table["hide_tool_from_step"], table["hide_tool_until_step"]) == (1, 3)
    assert json.loads((tmp_path / "run_info.json").read_text())["hide_tool_until_step"] == 3
    assert "tool hidden from step 1 until step 3" in (tmp_path / "table1.md").read_text()
    with np.load(tmp_path / "frames" / "I.npz", allow_pickle=False) as npz:
        grey = [steel_grey_pixels(frame) for frame in npz["frames"]]
    assert grey[0] > 50 and max(grey[1:3]) < 15 and grey[3] > 50
    # Refused when the command is read, before any checkpoint is looked for (none is given here).
    with pytest.raises(ValueError, match="--env.hide_tool_until_step=3 needs --env.hide_tool_from_step"):
        evaluate.evaluate_checkpoint(
            draccus.parse(evaluate.ForcepsEvalConfig, args=["--output_dir=o", "--env.hide_tool_until_step=3"])
        )


def test_closest_approach_script_gives_the_offset_at_each_trials_minimum(
    load_script, tmp_path, capsys, monkeypatch
):
    import sys

    closest_approach = load_script("closest_approach")

    def trial(area, tips, steps_to_min, in_view):
        return {
            "area": area,
            "sphere_position_m": [0.0, 0.05, 0.01],
            "initial_tool_tip_m": [0.0, 0.0, 0.05],
            "tool_tip_m": tips,
            "distance_mm": [
                float(np.linalg.norm(np.subtract(tip, [0.0, 0.05, 0.01]))) * 1000 for tip in tips
            ],
            "steps_to_min": steps_to_min,
            "min_distance_mm": 7.0,
            "tool_in_view": in_view,
        }

    trials = [  # area III stops 20 and 10 mm short along y; the second trial lost the tool from view first
        trial("III", [[0.0, 0.02, 0.01], [0.0, 0.03, 0.01], [0.0, 0.0, 0.05]], 2, [True, True, True]),
        trial("III", [[0.0, 0.04, 0.01], [0.0, 0.0, 0.05], [0.0, 0.0, 0.05]], 1, [False, True, True]),
        trial("I", [[0.01, 0.05, 0.01]], 0, [False]),  # never closer than its start: the start pose counts
    ]
    summary = closest_approach.closest_offsets(trials)
    assert list(summary) == ["I", "III"]
    assert summary["III"]["offset_mm"] == pytest.approx([0.0, -15.0, 0.0])
    assert summary["III"]["abs_offset_mm"] == pytest.approx([0.0, 15.0, 0.0])
    assert summary["III"]["out_of_view_before_min"] == 1
    assert summary["I"]["offset_mm"] == pytest.approx([0.0, -50.0, 40.0])
    assert summary["I"]["out_of_view_before_min"] == 0

    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "table1.json").write_text(json.dumps({"model": "tairnn", "trials": trials}))
    monkeypatch.setattr(sys, "argv", ["closest_approach.py", str(tmp_path / "run")])
    closest_approach.main()
    assert (
        "| III | 2 | 7.00 mm | +0.0 / -15.0 / +0.0 mm | 0.0 / 15.0 / 0.0 mm | 1 |" in capsys.readouterr().out
    )
    with pytest.raises(SystemExit, match="no table1.json"):
        monkeypatch.setattr(sys, "argv", ["closest_approach.py", str(tmp_path)])
        closest_approach.main()


def test_hidden_tool_effect_measures_the_first_steps_point_shift_and_the_rollouts_gap(
    load_script, tmp_path, capsys
):
    effect = load_script("hidden_tool_effect")

    def trial(seed, first_points, tips_mm, min_distance):
        return {
            "seed": seed,
            "min_distance_mm": min_distance,
            "initial_tool_tip_m": [0.0, 0.0, 0.0],
            "tool_tip_m": [[x / 1000, 0.0, 0.0] for x in tips_mm],
            "attention_points": [first_points, first_points],
        }

    def write(name, hidden, trials, checkpoint="ckpt"):
        table = {
            "model": "tairnn",
            "checkpoint": checkpoint,
            "distractors": "paper",
            "hide_tool_from_step": hidden,
        }
        (tmp_path / name).mkdir()
        (tmp_path / name / "table1.json").write_text(json.dumps({**table, "trials": trials}))
        return str(tmp_path / name)

    tips = [2.0 * (s + 1) for s in range(30)]  # 2 mm a step along x
    seen = write(
        "seen", None, [trial(1, [[0.5, 0.5], [0.2, 0.2]], tips, 8.0), trial(2, [[0.5, 0.5]] * 2, tips, 6.0)]
    )
    # hidden: trial 1's second point moves 3/64 of the image right (3 px), trial 2's first 6 px down; trial 1's
    # tip is 1 mm behind from the first step on, trial 2's 4 mm ahead from step 10 on; 9 is a trial not in view
    late = [x + (4.0 if s >= 9 else 0.0) for s, x in enumerate(tips)]
    unseen = write(
        "unseen",
        0,
        [
            trial(2, [[0.5, 0.5 + 6 / 64], [0.5, 0.5]], late, 7.0),
            trial(1, [[0.5, 0.5], [0.2 + 3 / 64, 0.2]], [x - 1.0 for x in tips], 11.0),
            trial(9, [[0.0, 0.0]] * 2, tips, 50.0),
        ],
    )
    effect.main([seen, unseen])
    row = capsys.readouterr().out.splitlines()[-1]
    # point shifts per point: (0 + 6) / 2 = 3 and (3 + 0) / 2 = 1.5 px; first move 2 mm; tip gaps (1 + 0) / 2, (1 + 4) / 2, (1 + 4) / 2
    assert (
        row
        == "| seen | TAIRNN | 2 | 2.25 (largest 3.00) | 2.00 | 0.50 / 2.50 / 2.50 | +2.00 ± 1.00 mm (closer in 0 of 2) |"
    )
    with pytest.raises(SystemExit):  # the hidden run first
        effect.main([unseen, seen])
    assert "put the in-view run first" in capsys.readouterr().err
    other = write("other", 0, [trial(1, [[0.5, 0.5]] * 2, tips, 8.0)], checkpoint="another")
    with pytest.raises(SystemExit):
        effect.main([seen, other])
    assert "differ in checkpoint" in capsys.readouterr().err


def test_open_loop_tool_effect_splits_the_change_along_and_across_the_demonstrated_motion(load_script):
    import torch

    script = load_script("open_loop_tool_effect")
    # one episode, two steps: the demonstration moves 1 mm along x, then stands still
    state = torch.zeros(1, 2, 7)
    action = torch.zeros(1, 2, 7)
    action[0, 0, 0] = 0.001
    episodes = {"observation.state": state, "action": action}
    in_view = (action[..., :3].numpy(), np.zeros((1, 2, 1, 2)))
    # hidden: 0.5 mm less far along x and 0.3 mm aside at the first step, 0.4 mm up at the still one; the point
    # moves (3, 4) px at both
    hidden_positions = np.array([[[0.0005, 0.0003, 0.0], [0.0, 0.0, 0.0004]]])
    hidden = (hidden_positions, np.full((1, 2, 1, 2), [3 / 64, 4 / 64]))
    e = script.effect(in_view, hidden, episodes, slice(0, 2))
    assert e["error_in_view_mm"] == pytest.approx(0.0, abs=1e-6)
    assert e["error_hidden_mm"] == pytest.approx((np.hypot(0.5, 0.3) + 0.4) / 2, abs=1e-4)
    assert e["change_mm"] == pytest.approx(e["error_hidden_mm"], abs=1e-6)
    assert e["demonstrated_step_mm"] == pytest.approx(1.0, abs=1e-4)
    assert e["progress_in_view_mm"] == pytest.approx(1.0, abs=1e-4)
    assert e["progress_hidden_mm"] == pytest.approx(0.5, abs=1e-4)
    # along and across count the moving step only
    assert e["along_mm"] == pytest.approx(-0.5, abs=1e-4) and e["less_progress"] == 1.0
    assert e["across_mm"] == pytest.approx(0.3, abs=1e-4)
    assert e["point_shift_px"] == pytest.approx(5.0)


def test_open_loop_tool_effect_takes_a_recording_hidden_over_a_window(load_script, tmp_path):
    import json

    script = load_script("open_loop_tool_effect")
    episodes = [{"seed": 11}, {"seed": 12}]

    def recording(name, **env):
        root = tmp_path / name
        (root / "meta").mkdir(parents=True)
        info = {"env": {"distractors": "paper", **env}, "recording": {"episodes": episodes}}
        (root / "meta" / "camera_info.json").write_text(json.dumps(info))
        return root

    view = recording("view")
    window = script.check_pair(view, recording("window", hide_tool_from_step=0, hide_tool_until_step=20))
    assert (window.from_step, window.until_step) == (0, 20)
    # the steps inside the window and after it come after the fixed stretches, none twice
    assert script.stretches(40, window) == [(0, 40), (0, 10), (10, 20), (20, 40), (0, 20)]
    late = script.check_pair(view, recording("late", hide_tool_from_step=20))
    assert script.stretches(30, late) == [(0, 30), (0, 10), (10, 20), (20, 30), (0, 20)]
    # hidden from the first frame on: the fixed stretches only
    assert script.stretches(12, script.check_pair(view, recording("all", hide_tool_from_step=0))) == [
        (0, 12),
        (0, 10),
        (10, 12),
    ]
    with pytest.raises(SystemExit, match="recorded with the tool in view"):
        script.check_pair(view, view)
    other = recording("other", hide_tool_from_step=0, hide_tool_until_step=20, distractors="strong")
    with pytest.raises(SystemExit, match="differ in distractors.*--env.hide_tool_until_step=20"):
        script.check_pair(view, other)


def test_attention_tool_window_fits_the_points_to_the_tool_over_the_chosen_steps(
    load_script, tmp_path, capsys
):
    script = load_script("attention_tool_window")
    rng = np.random.default_rng(0)

    def trial(seed):
        tool = rng.uniform(0.2, 0.8, size=(30, 2))
        # point 0 follows the tool over steps 10-19 only, point 1 never does
        follower = np.where(np.arange(30)[:, None] // 10 == 1, 0.5 * tool + 0.1, rng.uniform(size=(30, 2)))
        points = np.stack([follower, rng.uniform(size=(30, 2))], axis=1)
        return {
            "seed": seed,
            "attention_points": points.tolist(),
            "sphere_image_xy": [0.5, 0.5],
            "tool_tip_image_xy": tool.tolist(),
        }

    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "table1.json").write_text(
        json.dumps({"model": "tairnn", "trials": [trial(s) for s in range(3)]})
    )
    script.main([str(tmp_path / "run"), "--steps", "10", "20"])
    row = capsys.readouterr().out.splitlines()[-1].split(" | ")
    r2 = [float(v) for v in row[2].split(", ")]
    assert r2[0] == pytest.approx(1.0) and r2[1] < 0.5 and row[3] == "1 |"
    script.main([str(tmp_path / "run")])  # over the whole rollout the follower is mostly noise
    assert float(capsys.readouterr().out.splitlines()[-1].split(" | ")[2].split(", ")[0]) < 0.5
    with pytest.raises(SystemExit):
        script.main([str(tmp_path / "run"), "--steps", "20", "20"])


def test_tool_hidden_windows_pairs_each_hidden_run_with_the_one_in_view(load_script, tmp_path, capsys):
    script = load_script("tool_hidden_windows")

    def evaluation(name, distances, **hidden):
        trials = [
            {"seed": s, "min_distance_mm": d, "steps_to_min": 30, "success": d < 10}
            for s, d in enumerate(distances)
        ]
        table = {
            "model": "tairnn",
            "checkpoint": "ckpt",
            "distractors": "paper",
            **hidden,
            "overall": trial_stats.summarize_trials(trials),
            "trials": trials,
        }
        (tmp_path / name).mkdir()
        (tmp_path / name / "table1.json").write_text(json.dumps(table))
        return str(tmp_path / name)

    seen = evaluation("seen", [5.0, 8.0, 20.0, 12.0])
    window = evaluation("window", [9.0, 8.0, 16.0, 16.0], hide_tool_from_step=0, hide_tool_until_step=20)
    late = evaluation("late", [5.0, 8.0, 20.0, 12.0], hide_tool_from_step=20)
    script.main([seen, window, late])
    rows = capsys.readouterr().out.splitlines()
    assert rows[3].startswith("| in view | 11.25 ± ")
    # differences +4, 0, -4, +4: mean +1, sample SD sqrt(44 / 3), SE that over sqrt(4)
    assert rows[4].startswith("| steps 0-19 | 12.25 ± ") and rows[4].endswith(
        "| 50 % | +1.00 ± 1.91 mm (closer in 1 of 4) |"
    )
    assert rows[5].startswith("| from step 20 |")
    assert rows[5].endswith("+0.00 ± 0.00 mm (closer in 0 of 4) |")
    with pytest.raises(SystemExit):  # the hidden run first
        script.main([window, seen])
    other = evaluation("other", [1.0], hide_tool_from_step=0)
    with pytest.raises(SystemExit):  # not the same trials
        script.main([seen, other])
    elsewhere = evaluation("elsewhere", [5.0, 8.0, 20.0, 12.0], hide_tool_from_step=0, checkpoint="ckpt2")
    with pytest.raises(SystemExit):  # another checkpoint
        script.main([seen, elsewhere])
