"""`lerobot-tairnn-figures`: the paper's Figs. 5-8 and rollout videos from two saved evaluations.

Reads only what `lerobot-tairnn-eval --save_frames=true` wrote for each model (`table1.json` and
`frames/<area>.npz`), never a checkpoint or an env, so figures can be redrawn anywhere.

    lerobot-tairnn-figures --sarnn outputs/demo/sarnn --tairnn outputs/demo/tairnn \
        --output_dir outputs/demo/figures [--area II] [--step 20]

Writes fig5_trajectories.png, fig6_distance.png, fig7_attention_points.png, fig8_attention_maps.png and
rollout_<model>.mp4 (GIF when no H.264 encoder is available). Both models are shown on the same trial
(same area, same seed), the first trial of `--area` (the paper's Fig. 6 uses pattern II).
"""

import argparse
import json
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402

from lerobot_tairnn.trial_stats import AREAS, SUCCESS_RADIUS_MM  # noqa: E402

MODEL_COLORS = {"sarnn": "tab:blue", "tairnn": "tab:orange"}
MODEL_TITLES = {"sarnn": "Conventional model (SARNN)", "tairnn": "Proposed model (TAIRNN)"}
DPI = 90
MAX_PNG_BYTES = 190_000  # keep figures small enough to commit and to embed in the report


def load_run(eval_dir: str | Path) -> dict[str, Any]:
    """Load one evaluation: its table1.json and every frames/<area>.npz (plain arrays, no pickle)."""
    eval_dir = Path(eval_dir)
    table_path = eval_dir / "table1.json"
    if not table_path.is_file():
        raise FileNotFoundError(
            f"{table_path} not found: run lerobot-tairnn-eval --output_dir={eval_dir} first"
        )
    table = json.loads(table_path.read_text())
    frames = {}
    for area in AREAS:
        path = eval_dir / "frames" / f"{area}.npz"
        if path.is_file():
            with np.load(path, allow_pickle=False) as npz:
                frames[area] = {k: npz[k] for k in npz.files}
    return {"table": table, "frames": frames, "dir": eval_dir}


def pick_area(runs: Sequence[Mapping[str, Any]], preferred: str = "II") -> str:
    """`preferred` if every run saved frames for it, else the first area they all have."""
    common = [a for a in AREAS if all(a in r["frames"] for r in runs)]
    if not common:
        raise ValueError("no area has saved frames in every run: evaluate with --save_frames=true")
    return preferred if preferred in common else common[0]


def first_trial(table: Mapping[str, Any], area: str) -> dict[str, Any]:
    """The trial record of the first trial of `area` (the one whose frames are saved)."""
    trials = [t for t in table["trials"] if t["area"] == area]
    return min(trials, key=lambda t: t["trial_index"])


def _label(model: str) -> str:
    return MODEL_TITLES.get(model, model)


def _save(fig: plt.Figure, path: Path) -> Path:
    """Save a PNG; one over MAX_PNG_BYTES (noisy camera frames) is re-saved with a 256-colour palette."""
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    if path.stat().st_size > MAX_PNG_BYTES:
        from PIL import Image

        with Image.open(path) as img:
            quantized = img.convert("RGB").quantize(colors=256)
        quantized.save(path, optimize=True)
    return path


def plot_trajectories(runs: Mapping[str, Mapping], area: str, path: Path) -> Path:
    """Fig. 5: 3-D tool-tip trajectories of both models from the same start, with the 10 mm target sphere."""
    fig = plt.figure(figsize=(5.2, 4.4))
    ax = fig.add_subplot(projection="3d")
    sphere, extent = None, []
    for model, run in runs.items():
        arrays = run["frames"][area]
        tip_mm = np.asarray(arrays["tool_tip_m"], dtype=float) * 1000.0
        sphere = np.asarray(arrays["sphere_position_m"], dtype=float) * 1000.0
        color = MODEL_COLORS.get(model)
        extent.append(tip_mm)
        ax.plot(tip_mm[:, 0], tip_mm[:, 1], tip_mm[:, 2], color=color, lw=2, label=_label(model))
        ax.scatter(*tip_mm[0], color=color, marker="o", s=25)
        ax.scatter(*tip_mm[-1], color=color, marker="x", s=35)
    if sphere is not None:
        u, v = np.mgrid[0 : 2 * np.pi : 24j, 0 : np.pi : 12j]
        r = SUCCESS_RADIUS_MM
        ax.plot_surface(
            sphere[0] + r * np.cos(u) * np.sin(v),
            sphere[1] + r * np.sin(u) * np.sin(v),
            sphere[2] + r * np.cos(v),
            color="lightskyblue",
            alpha=0.35,
            linewidth=0,
        )
        extent += [sphere[None] - r, sphere[None] + r]
    points = np.concatenate(extent)
    ax.set_box_aspect(np.maximum(np.ptp(points, axis=0), 1.0))  # true proportions: the sphere looks round
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    seed = int(next(iter(runs.values()))["frames"][area]["seed"])
    ax.set_title(f"Tool-tip trajectories, area {area} (seed {seed})", fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path)


def plot_distance(runs: Mapping[str, Mapping], area: str, path: Path) -> Path:
    """Fig. 6: distance to the target over steps, one panel per model, the 10 mm success band shaded."""
    fig, axes = plt.subplots(1, len(runs), figsize=(4.2 * len(runs), 3.0), sharey=True, squeeze=False)
    for ax, (letter, (model, run)) in zip(axes[0], zip("abcdefgh", runs.items(), strict=False), strict=False):
        d = np.asarray(run["frames"][area]["distance_mm"], dtype=float)
        steps = np.arange(d.size)
        ax.axhspan(0, SUCCESS_RADIUS_MM, color="lightskyblue", alpha=0.4, label="success (< 10 mm)")
        ax.plot(steps, d, color=MODEL_COLORS.get(model), lw=2)
        i = int(np.argmin(d))
        ax.scatter([i], [d[i]], color="k", s=20, zorder=3, label=f"min {d[i]:.1f} mm @ {i}")
        ax.set_title(f"({letter}) {_label(model)}", fontsize=10)
        ax.set_xlabel("step")
        ax.set_xlim(0, d.size - 1)
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=8, loc="upper right")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("distance to target [mm]")
    return _save(fig, path)


def _frame_steps(n_frames: int, n_cols: int) -> list[int]:
    return sorted({int(round(s)) for s in np.linspace(0, n_frames - 1, n_cols)})


def plot_attention_points(runs: Mapping[str, Mapping], area: str, path: Path, n_cols: int = 6) -> Path:
    """Fig. 7: attention points (blue markers) on a sequence of camera frames, one row per model."""
    n_frames = min(len(run["frames"][area]["frames"]) for run in runs.values())
    cols = _frame_steps(n_frames, n_cols)
    fig, axes = plt.subplots(len(runs), len(cols), figsize=(1.5 * len(cols), 1.7 * len(runs)), squeeze=False)
    for row, (letter, (model, run)) in enumerate(zip("abcdefgh", runs.items(), strict=False)):
        arrays = run["frames"][area]
        frames = arrays["frames"]
        points = arrays.get("attention_points")
        h, w = frames.shape[1:3]
        for col, t in enumerate(cols):
            ax = axes[row][col]
            ax.imshow(frames[t])
            if points is not None:
                ax.scatter(
                    points[t, :, 0] * w, points[t, :, 1] * h, s=14, c="blue", edgecolors="white", lw=0.6
                )
            ax.set_xlim(-0.5, w - 0.5)
            ax.set_ylim(h - 0.5, -0.5)
            ax.set_xticks([])
            ax.set_yticks([])
            if row == 0:
                ax.set_title(f"step {t}", fontsize=8)
        axes[row][0].set_ylabel(f"({letter}) {model.upper()}", fontsize=9)
    fig.tight_layout(pad=0.3)
    return _save(fig, path)


def upsample(maps: np.ndarray, height: int, width: int) -> np.ndarray:
    """Bilinear resize of maps (..., Hm, Wm) to (..., height, width), aligned on pixel centres."""
    hm, wm = maps.shape[-2:]
    ys = np.clip((np.arange(height) + 0.5) * hm / height - 0.5, 0, hm - 1)
    xs = np.clip((np.arange(width) + 0.5) * wm / width - 0.5, 0, wm - 1)
    y0, x0 = np.floor(ys).astype(int), np.floor(xs).astype(int)
    y1, x1 = np.minimum(y0 + 1, hm - 1), np.minimum(x0 + 1, wm - 1)
    fy, fx = (ys - y0)[:, None], (xs - x0)[None, :]
    m = maps.astype(np.float32)
    top = m[..., y0[:, None], x0[None, :]] * (1 - fx) + m[..., y0[:, None], x1[None, :]] * fx
    bottom = m[..., y1[:, None], x0[None, :]] * (1 - fx) + m[..., y1[:, None], x1[None, :]] * fx
    return top * (1 - fy) + bottom * fy


def plot_attention_maps(runs: Mapping[str, Mapping], area: str, path: Path, step: int | None = None) -> Path:
    """Fig. 8: the k raw attention maps per model as heatmaps (red high, blue low) over the frame."""
    rows = {m: r for m, r in runs.items() if "attention_maps" in r["frames"][area]}
    if not rows:
        raise ValueError("no run saved attention maps")
    k = max(r["frames"][area]["attention_maps"].shape[1] for r in rows.values())
    n_frames = min(len(r["frames"][area]["attention_maps"]) for r in rows.values())
    step = n_frames // 4 if step is None else min(step, n_frames - 1)
    fig, axes = plt.subplots(len(rows), k, figsize=(1.5 * k, 1.7 * len(rows)), squeeze=False)
    for row, (letter, (model, run)) in enumerate(zip("abcdefgh", rows.items(), strict=False)):
        arrays = run["frames"][area]
        frame = arrays["frames"][step]
        h, w = frame.shape[:2]
        maps = upsample(arrays["attention_maps"][step], h, w)
        for ch in range(k):
            ax = axes[row][ch]
            ax.set_xticks([])
            ax.set_yticks([])
            if ch >= len(maps):
                ax.axis("off")
                continue
            m = maps[ch]
            ax.imshow(frame)
            ax.imshow((m - m.min()) / (np.ptp(m) + 1e-12), cmap="jet", alpha=0.55, vmin=0, vmax=1)
            if row == 0:
                ax.set_title(f"Ch. {ch + 1}", fontsize=8)
        axes[row][0].set_ylabel(f"({letter}) {model.upper()}", fontsize=9)
    fig.suptitle(f"Attention maps at step {step}, area {area}", fontsize=9)
    fig.tight_layout(pad=0.3)
    return _save(fig, path)


def draw_points(frame: np.ndarray, points: np.ndarray | None, scale: int = 4) -> np.ndarray:
    """Upscale an RGB frame by `scale` (nearest) and draw each normalised (x, y) point as a blue cross."""
    img = np.repeat(np.repeat(frame, scale, axis=0), scale, axis=1).copy()
    if points is None:
        return img
    h, w = img.shape[:2]
    arm = max(2, scale)
    for x, y in points:
        if not (np.isfinite(x) and np.isfinite(y)):
            continue
        c, r = int(np.clip(x * w, 0, w - 1)), int(np.clip(y * h, 0, h - 1))
        for color, half in (((255, 255, 255), 1), ((0, 0, 255), 0)):
            img[max(r - half, 0) : r + half + 1, max(c - arm, 0) : c + arm + 1] = color
            img[max(r - arm, 0) : r + arm + 1, max(c - half, 0) : c + half + 1] = color
    return img


def write_video(frames: Sequence[np.ndarray], path: Path, fps: int = 9) -> Path:
    """Write RGB frames as H.264 mp4 with PyAV; falls back to a GIF next to it (Pillow) without H.264."""
    frames = [np.ascontiguousarray(f) for f in frames]
    try:
        import av

        with av.open(str(path), mode="w") as container:
            stream = container.add_stream("libx264", rate=fps)
            stream.height, stream.width = frames[0].shape[:2]
            stream.pix_fmt = "yuv420p"
            for f in frames:
                for packet in stream.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                    container.mux(packet)
            for packet in stream.encode():
                container.mux(packet)
        return path
    except Exception as e:  # noqa: BLE001  (any encoder problem: fall back to a GIF)
        logging.warning("mp4 encoding failed (%s); writing a GIF instead", e)
        from PIL import Image

        gif = path.with_suffix(".gif")
        images = [Image.fromarray(f) for f in frames]
        images[0].save(gif, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
        return gif


def write_rollout_video(run: Mapping[str, Any], area: str, path: Path) -> Path:
    """A rollout video of one model's saved trial with its attention points drawn on every frame."""
    arrays = run["frames"][area]
    points = arrays.get("attention_points")
    frames = [draw_points(f, None if points is None else points[t]) for t, f in enumerate(arrays["frames"])]
    return write_video(frames, path)


def make_figures(
    runs: Mapping[str, str | Path], output_dir: str | Path, area: str = "II", step: int | None = None
) -> dict[str, Path]:
    """Draw Figs. 5-8 and one rollout video per model; `runs` maps model name -> eval output dir."""
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    loaded = {model: load_run(d) for model, d in runs.items()}
    area = pick_area(list(loaded.values()), area)
    seeds = {m: first_trial(r["table"], area)["seed"] for m, r in loaded.items()}
    if len(set(seeds.values())) > 1:
        logging.warning(
            "the runs used different seeds for area %s (%s): not the same initial state", area, seeds
        )
    out = {
        "fig5": plot_trajectories(loaded, area, output_dir / "fig5_trajectories.png"),
        "fig6": plot_distance(loaded, area, output_dir / "fig6_distance.png"),
        "fig7": plot_attention_points(loaded, area, output_dir / "fig7_attention_points.png"),
    }
    try:
        out["fig8"] = plot_attention_maps(loaded, area, output_dir / "fig8_attention_maps.png", step)
    except ValueError as e:
        logging.warning("fig8 skipped: %s", e)
    for model, run in loaded.items():
        out[f"video_{model}"] = write_rollout_video(run, area, output_dir / f"rollout_{model}.mp4")
    return out


def plot_data_efficiency(
    rows: Sequence[Mapping[str, Any]], path: str | Path, distractors: str = "paper"
) -> Path:
    """Success rate and minimum distance vs number of demonstrations, one line per model.

    `rows`: dicts with "model", "demos", "distractors" and "table" (a table1.json dict). A count with one run
    shows that run (min-distance error bars: SD over its trials); a count with several runs (training seeds)
    shows their mean, each run as a dot, and error bars of the SD over the runs.
    """
    path = Path(path)
    fig, (ax_s, ax_d) = plt.subplots(1, 2, figsize=(8.4, 3.2))
    models = sorted({r["model"] for r in rows})
    pooled_runs = 1
    for model in models:
        cells: dict[int, list[Mapping[str, Any]]] = {}
        for r in rows:
            if r["model"] == model and r["distractors"] == distractors:
                cells.setdefault(r["demos"], []).append(r["table"]["overall"])
        if not cells:
            continue
        demos = sorted(cells)
        pooled_runs = max(pooled_runs, *(len(c) for c in cells.values()))
        success = [[100 * o["success_rate"] for o in cells[n]] for n in demos]
        distance = [[o["min_distance_mm"]["mean"] for o in cells[n]] for n in demos]
        distance_sd = [
            cells[n][0]["min_distance_mm"]["sd"] if len(cells[n]) == 1 else float(np.std(d, ddof=1))
            for n, d in zip(demos, distance, strict=True)
        ]
        color = MODEL_COLORS.get(model)
        ax_s.plot(demos, [np.mean(v) for v in success], "o-", color=color, label=model.upper())
        ax_d.errorbar(
            demos,
            [np.mean(d) for d in distance],
            yerr=distance_sd,
            fmt="o-",
            color=color,
            capsize=3,
            label=model.upper(),
        )
        for n, v, d in zip(demos, success, distance, strict=True):
            if len(v) > 1:
                ax_s.plot([n] * len(v), v, ".", color=color, alpha=0.45)
                ax_d.plot([n] * len(d), d, ".", color=color, alpha=0.45)
    ax_s.axhline(80, color="gray", ls="--", lw=1, label="target 80 %")
    ax_d.axhspan(0, SUCCESS_RADIUS_MM, color="lightskyblue", alpha=0.4)
    counts = sorted({r["demos"] for r in rows if r["distractors"] == distractors})
    for ax, label in ((ax_s, "success rate [%]"), (ax_d, "min distance [mm]")):
        ax.set_xscale("log")
        # Label the counts that were run; the log axis' default minor labels (2x10^1 ...) overlap.
        ax.set_xticks(counts, [str(c) for c in counts])
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("demonstrations")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    ax_s.set_ylim(-3, 103)
    pooled = f"; mean of {pooled_runs} training seeds, dots: each run" if pooled_runs > 1 else ""
    fig.suptitle(f"Data efficiency (distractors: {distractors}{pooled})", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--sarnn", required=True, help="lerobot-tairnn-eval output dir of the SARNN model")
    parser.add_argument("--tairnn", required=True, help="lerobot-tairnn-eval output dir of the TAIRNN model")
    parser.add_argument("--output_dir", required=True, help="where the figures and videos go")
    parser.add_argument("--area", default="II", choices=AREAS, help="initial area of the trial shown")
    parser.add_argument("--step", type=int, default=None, help="step shown in Fig. 8 (default: a quarter in)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s", force=True)
    out = make_figures({"sarnn": args.sarnn, "tairnn": args.tairnn}, args.output_dir, args.area, args.step)
    for name, path in out.items():
        print(f"{name}: {path}")


if __name__ == "__main__":
    main()
