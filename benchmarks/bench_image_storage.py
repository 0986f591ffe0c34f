"""PNG-in-parquet vs AV1 video for the recorder's images: recording time, size and training-window loading.

Records the same small dataset twice with `lerobot_tairnn.record.record` (use_videos=False and True), then
reads random training windows through `LeRobotDataset(..., delta_timestamps=...)` the way `lerobot-train`
does for a recurrent policy: a long image window (150 offsets, as TAIRNN/SARNN use) and a short one
(16 offsets). Prints samples/s and frames/s for each. Single process (num_workers=0). The video is read with
each decoder LeRobot can use here (PyAV, and torchcodec when it loads), the decoders alternating over
`--rounds` rounds (the best round is printed), with a check that they return the same frames.

    MUJOCO_GL=egl python benchmarks/bench_image_storage.py --episodes 3 --long-samples 20 --short-samples 100
"""

import argparse
import logging
import random
import shutil
import tempfile
import time
from pathlib import Path

from lerobot_tairnn.record import DatasetRecordConfig, RecordConfig, RecordEnvConfig, record


def dir_size_mb(root: Path) -> float:
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file()) / 2**20


def video_backends() -> list[str]:
    from lerobot.utils.import_utils import get_safe_default_video_backend

    return ["pyav"] + (["torchcodec"] if get_safe_default_video_backend() == "torchcodec" else [])


def open_windows(repo_id: str, root: Path, offsets: list[int], video_backend: str | None = None):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    fps = LeRobotDataset(repo_id, root=root).fps
    keys = ["observation.image", "observation.state", "action"]
    delta_timestamps = {k: [i / fps for i in offsets] for k in keys}
    return LeRobotDataset(repo_id, root=root, delta_timestamps=delta_timestamps, video_backend=video_backend)


def time_windows(
    repo_id: str,
    root: Path,
    offsets: list[int],
    num_samples: int,
    seed: int = 0,
    video_backend: str | None = None,
) -> dict:
    """Load `num_samples` random windows of `len(offsets)` frames; returns rates."""
    ds = open_windows(repo_id, root, offsets, video_backend)
    rng = random.Random(seed)
    indices = [rng.randrange(len(ds)) for _ in range(num_samples)]
    ds[indices[0]]  # warm-up: opens files / decoders
    start = time.perf_counter()
    for idx in indices:
        item = ds[idx]
    elapsed = time.perf_counter() - start
    assert item["observation.image"].shape[0] == len(offsets)
    return {
        "samples_per_s": num_samples / elapsed,
        "frames_per_s": num_samples * len(offsets) / elapsed,
        "s_per_sample": elapsed / num_samples,
    }


def decoders_agree(repo_id: str, root: Path, offsets: list[int], num_windows: int = 20) -> bool:
    """Whether every video decoder returns the same frames for the same random windows."""
    datasets = [open_windows(repo_id, root, offsets, backend) for backend in video_backends()]
    indices = random.Random(2).sample(range(len(datasets[0])), min(num_windows, len(datasets[0])))
    return all(
        all(datasets[0][i]["observation.image"].equal(ds[i]["observation.image"]) for ds in datasets[1:])
        for i in indices
    )


def mean_pixel_difference(png_root: Path, video_root: Path, num_frames: int = 50) -> float:
    """Mean absolute difference of the same frames read back from both stores (AV1 is lossy)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    png = LeRobotDataset("local/bench_image_storage", root=png_root)
    video = LeRobotDataset("local/bench_image_storage", root=video_root)
    indices = random.Random(1).sample(range(len(png)), min(num_frames, len(png)))
    diffs = [
        (png[i]["observation.image"] - video[i]["observation.image"]).abs().mean().item() for i in indices
    ]
    return sum(diffs) / len(diffs)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--long-window", type=int, default=150, help="image offsets in the long window")
    parser.add_argument("--short-window", type=int, default=16, help="image offsets in the short window")
    parser.add_argument("--long-samples", type=int, default=20)
    parser.add_argument("--short-samples", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=2, help="rounds of the video decoders, alternating")
    parser.add_argument("--workdir", type=Path, default=None, help="kept if given; a temp dir otherwise")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)

    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="bench_image_storage_"))
    # Windows end one step ahead of the current frame, as a predictive policy reads them.
    long_offsets = list(range(-(args.long_window - 2), 2))
    short_offsets = list(range(-(args.short_window - 2), 2))
    rows = []
    try:
        for use_videos in (False, True):
            name = "video (AV1)" if use_videos else "png (parquet)"
            root = workdir / ("video" if use_videos else "png")
            shutil.rmtree(root, ignore_errors=True)
            cfg = RecordConfig(
                dataset=DatasetRecordConfig(
                    repo_id="local/bench_image_storage",
                    root=str(root),
                    num_episodes=args.episodes,
                    use_videos=use_videos,
                ),
                env=RecordEnvConfig(),
            )
            start = time.perf_counter()
            record(cfg)
            record_s = time.perf_counter() - start
            if not use_videos:
                long = time_windows(cfg.dataset.repo_id, root, long_offsets, args.long_samples)
                short = time_windows(cfg.dataset.repo_id, root, short_offsets, args.short_samples)
                rows.append((name, record_s, dir_size_mb(root), long, short))
                continue
            best = {}
            for _ in range(args.rounds):
                for backend in video_backends():
                    long = time_windows(
                        cfg.dataset.repo_id, root, long_offsets, args.long_samples, video_backend=backend
                    )
                    short = time_windows(
                        cfg.dataset.repo_id, root, short_offsets, args.short_samples, video_backend=backend
                    )
                    if backend not in best or long["samples_per_s"] > best[backend][0]["samples_per_s"]:
                        best[backend] = (long, short)
            for backend, (long, short) in best.items():
                rows.append((f"{name}, {backend}", record_s, dir_size_mb(root), long, short))
            same_frames = decoders_agree(cfg.dataset.repo_id, root, long_offsets)
        pixel_error = mean_pixel_difference(workdir / "png", workdir / "video")
    finally:
        if args.workdir is None:
            shutil.rmtree(workdir, ignore_errors=True)

    print(f"\nvideo vs png pixels (same seeds), mean |difference| in [0, 1]: {pixel_error:.4f}")
    print(f"video decoders {' and '.join(video_backends())}: same frames in every window: {same_frames}")
    print(f"{args.episodes} episodes, windows of {args.long_window} and {args.short_window} offsets")
    print(
        f"{'storage':<26} {'record s':>8} {'MB':>6}   {'long: samples/s':>15} {'frames/s':>9}   "
        f"{'short: samples/s':>16} {'frames/s':>9}"
    )
    for name, record_s, size_mb, long, short in rows:
        print(
            f"{name:<26} {record_s:8.1f} {size_mb:6.2f}   "
            f"{long['samples_per_s']:15.2f} {long['frames_per_s']:9.0f}   "
            f"{short['samples_per_s']:16.2f} {short['frames_per_s']:9.0f}"
        )


if __name__ == "__main__":
    main()
