"""Training throughput and action latency of SARNN and TAIRNN on this CPU, beside the fp32 matmul peak.

    python benchmarks/bench_training.py            # all figures, about 3 minutes on 2 cores
    python benchmarks/bench_training.py --quick    # fewer repeats
    python benchmarks/bench_training.py --latency-only --threads=1   # select_action alone, on one core

Prints, measured side by side in one run (the machines are shared and noisy: compare ratios):
- the fp32 matmul peak (GFLOP/s) of a large square matmul, and the bfloat16 one; the fp32 peak is measured
  again before every training row ('peak'), and each row's share is taken of the best peak of the whole run
  (a row measured while other jobs held the shared cores shows a low peak beside it);
- training frames/s and achieved GFLOP/s (forward + backward convolutions and matmuls counted by
  torch.utils.flop_counter) for both models on the reference SARNN shapes (58x58 maps, strides 1,1,1) and on
  the quick preset (the model settings of `configs/train_<model>_quick.json`: 14x14 maps, strides 2,2,1, the
  second target and, for TAIRNN, the soft-argmax points and the spread penalty), for a few encoder batch
  shapes (`encoder_chunk_frames`), in fp32 and in bfloat16 autocast (`--policy.use_amp=true`);
- `select_action` latency (processors excluded) at batch 1: median and p95 in ms, in fp32 and under the
  bfloat16 autocast both evaluators use for a `use_amp` checkpoint.
Synthetic batches shaped like the recorded data (64x64, k = 6, 7-D state), so no dataset is needed.
"""

import argparse
import json
import statistics
import time
from pathlib import Path

import torch
from lerobot.configs import FeatureType, PolicyFeature
from torch.utils.flop_counter import FlopCounterMode, conv_flop_count, register_flop_formula

from lerobot_tairnn.fused_conv import fused_kernel_available
from lerobot_tairnn.policies.sarnn import SARNNConfig, SARNNPolicy
from lerobot_tairnn.policies.tairnn import TAIRNNConfig, TAIRNNPolicy
from lerobot_tairnn.predictive_rnn import cpu_has_native_bf16

CAMERA_POSE = [0.0, -0.13, 0.15, 0.358, -0.934, 0.0, 0.0]
INPUTS = {
    "observation.image": PolicyFeature(FeatureType.VISUAL, (3, 64, 64)),
    "observation.state": PolicyFeature(FeatureType.STATE, (7,)),
}
OUTPUTS = {"action": PolicyFeature(FeatureType.ACTION, (7,))}
CONFIGS = Path(__file__).resolve().parent.parent / "configs"
# Fields of a train config's policy section that set the run (where and in what precision it trains, and
# lerobot-train's optimiser), not the model being timed.
RUN_SETTINGS = {"type", "device", "use_amp", "push_to_hub", "optimizer_lr", "scheduler_warmup_steps"}


# Training fuses each convolution with its LeakyReLU (lerobot_tairnn/fused_conv.py) through oneDNN ops the
# FLOP counter has no formula for; they do the work of the convolutions they replace.
if fused_kernel_available():

    @register_flop_formula(torch.ops.mkldnn._convolution_pointwise)
    def _fused_conv_flop(x_shape, w_shape, *args, out_shape=None, **kwargs) -> int:
        return conv_flop_count(x_shape, w_shape, out_shape, transposed=False)

    @register_flop_formula(torch.ops.mkldnn._convolution_transpose_pointwise)
    def _fused_conv_transpose_flop(x_shape, w_shape, *args, out_shape=None, **kwargs) -> int:
        return conv_flop_count(x_shape, w_shape, out_shape, transposed=True)


def make_policy(name: str, **overrides):
    config_cls, policy_cls = (SARNNConfig, SARNNPolicy) if name == "sarnn" else (TAIRNNConfig, TAIRNNPolicy)
    extra = {"camera_pose": CAMERA_POSE} if name == "tairnn" else {}
    config = config_cls(input_features=INPUTS, output_features=OUTPUTS, device="cpu", **extra, **overrides)
    return policy_cls(config)


def quick_preset(name: str) -> dict:
    """The model settings of `configs/train_<name>_quick.json`, so that the quick rows time what it trains."""
    policy = json.loads((CONFIGS / f"train_{name}_quick.json").read_text())["policy"]
    return {key: value for key, value in policy.items() if key not in RUN_SETTINGS}


def training_batch(batch_size: int, steps: int, actions: int | None = None) -> dict[str, torch.Tensor]:
    """`steps` + 1 frames and `actions` actions (default `steps`; more with a future_pose_horizon)."""
    actions = steps if actions is None else actions
    pad = torch.zeros(batch_size, max(steps + 1, actions), dtype=torch.bool)
    return {
        "observation.image": torch.rand(batch_size, steps + 1, 3, 64, 64),
        "observation.state": torch.rand(batch_size, steps + 1, 7) * 2 - 1,
        "action": torch.rand(batch_size, actions, 7) * 2 - 1,
        "observation.image_is_pad": pad[:, : steps + 1],
        "observation.state_is_pad": pad[:, : steps + 1],
        "action_is_pad": pad[:, :actions],
    }


def matmul_peak_gflops(size: int = 2048, repeats: int = 10, dtype=torch.float32) -> float:
    a, b = torch.rand(size, size, dtype=dtype), torch.rand(size, size, dtype=dtype)
    a @ b
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - start)
    return 2 * size**3 / best / 1e9


def train_step(policy, optimizer, batch, amp: bool = False):
    # What lerobot-train does with --policy.use_amp=true on a CPU: autocast to bfloat16 around the forward.
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):
        loss, _ = policy.forward(batch)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()


def best_step_seconds(policy, optimizer, batch, amp: bool, repeats: int) -> float:
    """The fastest of `repeats` optimiser steps, in seconds."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        train_step(policy, optimizer, batch, amp)
        best = min(best, time.perf_counter() - start)
    return best


def training_speed(policy, batch_size: int, repeats: int, amp: bool) -> tuple[float, float]:
    """(frames/s, achieved GFLOP/s) of optimiser steps on a synthetic batch, best of `repeats`; the FLOPs
    are counted once in fp32 (autocast changes the precision, not the work)."""
    policy.train()
    optimizer = torch.optim.Adam(policy.parameters())
    steps = policy.config.sequence_length
    batch = training_batch(batch_size, steps, len(policy.config.action_delta_indices))
    with FlopCounterMode(display=False) as counter:
        train_step(policy, optimizer, batch)
    flops = counter.get_total_flops()
    train_step(policy, optimizer, batch, amp)  # warm-up: oneDNN picks its kernels for the new dtype
    best = best_step_seconds(policy, optimizer, batch, amp, repeats)
    return batch_size * steps / best, flops / best / 1e9


def action_latency_ms(policy, calls: int, amp: bool = False) -> tuple[float, float]:
    policy.eval()
    obs = {"observation.image": torch.rand(1, 3, 64, 64), "observation.state": torch.rand(1, 7) * 2 - 1}
    times = []
    # select_action runs under no_grad itself; the autocast is what lerobot-eval adds for use_amp.
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):
        for _ in range(20):
            policy.select_action(obs)
        for _ in range(calls):
            start = time.perf_counter()
            policy.select_action(obs)
            times.append((time.perf_counter() - start) * 1e3)
    times.sort()
    return statistics.median(times), times[int(0.95 * len(times))]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="fewer repeats")
    parser.add_argument("--latency-only", action="store_true", help="only the select_action rows")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (default: PyTorch's choice)")
    parser.add_argument(
        "--emulated-bf16",
        action="store_true",
        help="also time the 'bf16 amp' rows on a CPU without bfloat16 instructions (slow: 3-14x fp32)",
    )
    args = parser.parse_args()
    repeats = 2 if args.quick else 4
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.latency_only:
        print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
        print_action_latency(calls=100 if args.quick else 300)
        return
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    peak = matmul_peak_gflops()
    print(f"fp32 matmul peak: {peak:.1f} GFLOP/s (again before every row below: 'peak')")
    precisions = (False, True)
    if cpu_has_native_bf16() or args.emulated_bf16:
        # Emulated on an AVX2-only CPU: 0.3 GFLOP/s, about a minute per 2048^3 matmul.
        print(f"bf16 matmul peak: {matmul_peak_gflops(dtype=torch.bfloat16):.1f} GFLOP/s")
    if not cpu_has_native_bf16():
        print(
            "This CPU has no bfloat16 instructions: the policies' configs switch --policy.use_amp off here,"
        )
        if args.emulated_bf16:
            print("so lerobot-train trains in fp32; the 'bf16 amp' rows below are emulated.")
        else:
            # Emulated, the bf16 rows train at 12 frames/s on an AVX2-only CPU (fp32: 170).
            print(
                "so lerobot-train trains in fp32; the 'bf16 amp' rows are left out (--emulated-bf16 adds them)."
            )
            precisions = (False,)
    print()

    presets = {
        "reference shapes (58x58, strides 1,1,1, batch 5 x 24 steps)": dict(
            settings=lambda name: dict(encoder_strides=(1, 1, 1), sequence_length=24),
            batch_size=5,
            chunks=(0, 16, 40),
        ),
        "quick preset (14x14, strides 2,2,1, batch 8 x 48 steps)": dict(
            settings=quick_preset, batch_size=8, chunks=(0, 64, 128)
        ),
    }
    header = f"{'shapes':<58} {'model':<7} {'chunk':>5} {'precision':>10} {'frames/s':>9} {'GFLOP/s':>8} {'peak':>6}"
    print(header)
    rows = []
    for label, preset in presets.items():
        for name in ("sarnn", "tairnn"):
            for chunk in preset["chunks"]:
                for amp in precisions:
                    policy = make_policy(name, **preset["settings"](name), encoder_chunk_frames=chunk)
                    row_peak = matmul_peak_gflops(repeats=5)
                    peak = max(peak, row_peak)
                    fps, gflops = training_speed(policy, preset["batch_size"], repeats, amp)
                    precision = "bf16 amp" if amp else "fp32"
                    row = f"{label:<58} {name:<7} {chunk:>5} {precision:>10} {fps:>9.0f} {gflops:>8.1f}"
                    rows.append((row, gflops))
                    print(f"{row} {row_peak:>6.0f}", flush=True)
    print(f"\nShare of the best fp32 matmul peak of this run, {peak:.1f} GFLOP/s:")
    print(f"{header[:-7]} {'of peak':>8}")
    for row, gflops in rows:
        print(f"{row} {gflops / peak:>7.0%}")
    print()
    print_action_latency(calls=100 if args.quick else 300)


def print_action_latency(calls: int) -> None:
    for strides in ((2, 2, 1), (1, 1, 1)):
        for name in ("sarnn", "tairnn"):
            settings = quick_preset(name) if strides == (2, 2, 1) else {"encoder_strides": strides}
            policy = make_policy(name, **settings)
            for amp in (False, True):
                median, p95 = action_latency_ms(policy, calls, amp)
                print(
                    f"select_action batch 1, {name:<6} strides {strides} {'bf16 amp' if amp else 'fp32':>8}: "
                    f"median {median:.2f} ms, p95 {p95:.2f} ms",
                    flush=True,
                )


if __name__ == "__main__":
    main()
