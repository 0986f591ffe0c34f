"""Figures and videos from two synthetic saved evaluations (the eval output layout, no env, no policy)."""

import json

import numpy as np
import pytest

from lerobot_tairnn import evaluate, figures
from lerobot_tairnn.trial_stats import AREAS

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _fake_eval(out_dir, model, approach_gain, steps=12, k=6, seed_base=0):
    """Write table1.json and frames/<area>.npz like `lerobot-tairnn-eval --save_frames=true` does."""
    rng = np.random.default_rng(1)
    trials = []
    (out_dir / "frames").mkdir(parents=True)
    for a, area in enumerate(AREAS):
        sphere = np.array([0.02 * (a - 2), 0.01, 0.01])
        start = np.array([0.0, -0.005, 0.06])
        frac = 1 - np.exp(-approach_gain * np.arange(steps + 1))[:, None]
        tip = start + frac * (sphere - start)
        distance = 1000 * np.linalg.norm(tip - sphere, axis=1)
        yy, xx = np.mgrid[0:64, 0:64]
        blob = np.exp(-((xx - 20 - a) ** 2 + (yy - 30) ** 2) / 30.0)
        frame = np.stack([150 + 80 * blob, 40 + 20 * yy / 64, 40 + 150 * blob], axis=-1)
        frames = np.repeat(frame[None], steps, axis=0).astype(np.uint8)
        maps = rng.random((steps, k, 8, 8)).astype(np.float32)
        maps /= maps.sum(axis=(-1, -2), keepdims=True)
        points = rng.random((steps, k, 2)).astype(np.float32)
        np.savez_compressed(
            out_dir / "frames" / f"{area}.npz",
            frames=frames,
            attention_maps=maps.astype(np.float16),
            attention_points=points,
            distance_mm=distance.astype(np.float32),
            tool_tip_m=tip.astype(np.float32),
            sphere_position_m=sphere.astype(np.float32),
            tool_in_view=np.ones(steps, bool),
            seed=np.int64(seed_base + a),
            area=np.str_(area),
        )
        i = int(np.argmin(distance))
        trials.append(
            {
                "area": area,
                "trial_index": 0,
                "seed": seed_base + a,
                "min_distance_mm": float(distance[i]),
                "steps_to_min": i,
                "success": bool(distance.min() <= 10),
            }
        )
    evaluate.write_outputs(evaluate.build_table(model, "fake", "paper", trials), out_dir)
    return out_dir


@pytest.fixture
def runs(tmp_path):
    return {
        "sarnn": _fake_eval(tmp_path / "sarnn", "sarnn", 0.05),
        "tairnn": _fake_eval(tmp_path / "tairnn", "tairnn", 0.3),
    }


def test_figures_from_saved_runs(runs, tmp_path):
    out = tmp_path / "figures"
    figures.main(["--sarnn", str(runs["sarnn"]), "--tairnn", str(runs["tairnn"]), "--output_dir", str(out)])
    for name in ("fig5_trajectories", "fig6_distance", "fig7_attention_points", "fig8_attention_maps"):
        path = out / f"{name}.png"
        assert path.is_file(), name
        data = path.read_bytes()
        assert data[:8] == PNG_MAGIC and 1_000 < len(data) < 200_000, (name, len(data))
    for model in ("sarnn", "tairnn"):
        videos = list(out.glob(f"rollout_{model}.*"))
        assert len(videos) == 1 and videos[0].stat().st_size > 1_000


def test_noisy_frames_still_give_small_pngs(runs, tmp_path):
    run = figures.load_run(runs["sarnn"])
    rng = np.random.default_rng(0)
    run["frames"]["II"]["frames"] = rng.integers(0, 255, run["frames"]["II"]["frames"].shape, dtype=np.uint8)
    path = figures.plot_attention_maps({"sarnn": run, "tairnn": run}, "II", tmp_path / "f8.png")
    assert path.stat().st_size < 200_000


def test_video_decodes_with_points(runs, tmp_path):
    run = figures.load_run(runs["tairnn"])
    path = figures.write_rollout_video(run, "II", tmp_path / "v.mp4")
    if path.suffix == ".mp4":
        import av

        with av.open(str(path)) as container:
            decoded = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
        assert len(decoded) == 12 and decoded[0].shape == (256, 256, 3)


def test_draw_points_and_upsample():
    frame = np.zeros((8, 8, 3), np.uint8)
    img = figures.draw_points(frame, np.array([[0.5, 0.5]]), scale=4)
    assert img.shape == (32, 32, 3) and tuple(img[16, 16]) == (0, 0, 255)
    maps = np.zeros((2, 4, 4))
    maps[:, 1, 2] = 1.0
    up = figures.upsample(maps, 16, 16)
    assert up.shape == (2, 16, 16)
    r, c = np.unravel_index(np.argmax(up[0]), up[0].shape)
    assert 4 <= r < 8 and 8 <= c < 12


def test_missing_eval_dir_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="lerobot-tairnn-eval"):
        figures.load_run(tmp_path / "nothing")


def test_data_efficiency_figure(runs, tmp_path):
    table = json.loads((runs["tairnn"] / "table1.json").read_text())
    rows = [
        {"model": m, "demos": d, "distractors": "paper", "table": table}
        for m in ("sarnn", "tairnn")
        for d in (15, 45, 135)
    ]
    path = figures.plot_data_efficiency(rows, tmp_path / "eff.png")
    assert path.read_bytes()[:8] == PNG_MAGIC


def test_data_efficiency_figure_pools_training_seeds(monkeypatch, tmp_path):
    def overall(distance, success):
        return {"overall": {"min_distance_mm": {"mean": distance, "sd": 9.0}, "success_rate": success}}

    rows = [
        {"model": "tairnn", "demos": n, "distractors": "paper", "table": overall(d, s)}
        for n, d, s in ((15, 20.0, 0.2), (15, 10.0, 0.4), (45, 8.0, 0.7), (45, 12.0, 0.5), (45, 10.0, 0.6))
    ]
    drawn = {}
    monkeypatch.setattr(figures, "_save", lambda fig, path: drawn.setdefault("fig", fig) and path)
    figures.plot_data_efficiency(rows, tmp_path / "eff.png")
    ax_s, ax_d = drawn["fig"].axes
    mean_line = ax_d.lines[0]
    assert list(mean_line.get_xdata()) == [15, 45]
    assert list(mean_line.get_ydata()) == pytest.approx([15.0, 10.0])
    assert list(ax_s.lines[0].get_ydata()) == pytest.approx([30.0, 60.0])
    runs_at_45 = [line for line in ax_d.lines[1:] if list(line.get_xdata()) == [45, 45, 45]]
    assert sorted(runs_at_45[0].get_ydata()) == [8.0, 10.0, 12.0]  # each run as a dot
    assert "3 training seeds" in drawn["fig"].texts[0].get_text()


def test_demo_and_study_reports_from_saved_runs(tmp_path):
    from lerobot_tairnn import demo, study

    out = tmp_path / "demo"
    for model, gain in (("sarnn", 0.05), ("tairnn", 0.3)):
        for level in demo.DISTRACTOR_LEVELS:
            _fake_eval(out / demo.eval_dir_name(model, level), model, gain)
    demo.draw_figures(out)
    timer = demo.StageTimer(out)
    timer.run("figures", lambda: "reused")
    settings = {
        "trials_per_area": 1,
        "seed": 0,
        "num_episodes": 15,
        "steps": 12,
        "data_root": str(out / "data"),
    }
    text = demo.write_report(out, timer, settings).read_text()
    assert "| **SARNN (this run)** | Minimum Distance to Target [mm] |" in text
    assert "| Prop. (paper) | Minimum Distance to Target [mm] | 10.00 ± 0.51 |" in text
    assert "| Conv. (paper) | Steps to Minimum Distance | 33.0 ± 3.0 |" in text
    assert "![Fig. 5" in text and "(figures/fig8_attention_maps.png)" in text
    assert "| TAIRNN | strong |" in text and "logical cores" in text

    rows = [
        {
            "model": m,
            "demos": n,
            "distractors": lv,
            "table": demo.load_json(out / demo.eval_dir_name(m, lv) / "table1.json"),
        }
        for m in demo.MODELS
        for n in (15, 45)
        for lv in demo.DISTRACTOR_LEVELS
    ]
    settings["train_steps"] = {15: {"sarnn": 1500, "tairnn": 1500}, 45: {"sarnn": 2250, "tairnn": 2250}}
    report = study.write_study_report(tmp_path / "study", rows, demo.StageTimer(tmp_path / "study"), settings)
    text = report.read_text()
    assert "seed, for 1500 / 2250 optimiser steps with 15 / 45 demonstrations. One training seed" in text
    assert "| TAIRNN | 45 | paper |" in text and "Every area ≥ 80 %" in text
    assert (tmp_path / "study" / "figures" / "data_efficiency_paper.png").is_file()


def test_the_study_report_pools_training_seeds_and_pairs_them(tmp_path):
    from lerobot_tairnn import demo, study

    def table(distance: float, success: float, area_success: float) -> dict:
        areas = {a: {"success_rate": area_success, "n": 10} for a in AREAS}
        overall = {
            "min_distance_mm": {"mean": distance, "sd": 1.0},
            "success_rate": success,
            "steps_to_min": {"mean": 40.0, "sd": 5.0},
        }
        return {"overall": overall, "areas": areas}

    # SARNN 10 / 14 mm, TAIRNN 9 / 11 mm on seeds 1000 / 2000: TAIRNN 1 and 3 mm closer
    runs = {("sarnn", 1000): (10.0, 0.6), ("sarnn", 2000): (14.0, 0.4), ("tairnn", 1000): (9.0, 0.7)}
    runs[("tairnn", 2000)] = (11.0, 0.9)
    rows = [
        {
            "model": m,
            "demos": 45,
            "distractors": "paper",
            "seed": s,
            "table": table(d, r, 0.9 if (m, s) == ("tairnn", 2000) else 0.5),
        }
        for (m, s), (d, r) in runs.items()
    ]
    settings = {"trials_per_area": 10, "seed": 0, "steps": 100, "train_steps": {}}
    text = study.write_study_report(tmp_path, rows, demo.StageTimer(tmp_path), settings).read_text()
    assert "on training seeds 1000 / 2000" in text
    assert "mean ± SD over the training seeds" in text
    assert "| SARNN | 45 | 50.0 ± 14.1 % | 12.00 ± 2.83 |" in text
    assert "| TAIRNN | 45 | 80.0 ± 14.1 % | 10.00 ± 1.41 |" in text
    assert "| TAIRNN | 45 | 2000 | 11.00 ± 1.00 mm, 90 % |" in text
    assert "| 45 | -2.00 ± 1.00 mm (2) |" in text  # mean of -1 and -3, SE = SD / sqrt(2)
    assert "| TAIRNN | 45 | paper | 2000 | 90 % / 90 % / 90 % / 90 % / 90 % | yes |" in text
    assert "| TAIRNN | 45 | 70 % / 70 % / 70 % / 70 % / 70 % |" in text  # 5 + 9 of 20 trials per area
    assert "TAIRNN meets the target with: 45 demos / paper (seed 2000)." in text
