"""Training speed with the image loss on a random share of the frames (`--policy.image_loss_frame_fraction`)
against every frame, side by side in one process.

    python benchmarks/bench_image_loss_subset.py            # about a minute on 2 cores
    python benchmarks/bench_image_loss_subset.py --quick    # fewer rounds, 30 s
    python benchmarks/bench_image_loss_subset.py --threads=1  # one core, as each model of `make demo` trains

On the quick preset's shapes (14x14 maps, batch 8 x 48 steps, fp32 as on a CPU without bfloat16 instructions)
one policy per fraction, all from the same seed, takes optimiser steps on the same synthetic batch, the
fractions alternating step by step so that all see the same load on the shared cores. Prints each fraction's
fastest step and its speed-up over rebuilding every frame. Synthetic batches as in bench_training.py.
"""

import argparse
import time

import torch
from bench_training import make_policy, train_step, training_batch

from lerobot_tairnn.cpu_memory import keep_freed_memory

FRACTIONS = (1.0, 0.5, 0.25, 0.125)
BATCH_SIZE, SEQUENCE_LENGTH = 8, 48  # the quick preset's


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="fewer rounds")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (default: PyTorch's choice)")
    args = parser.parse_args()
    rounds = 3 if args.quick else 6
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    keep_freed_memory()  # what a policy built on the CPU does in lerobot-train
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {rounds} rounds")
    batch = training_batch(BATCH_SIZE, SEQUENCE_LENGTH)
    for name in ("sarnn", "tairnn"):
        runs = {}
        for fraction in FRACTIONS:
            torch.manual_seed(0)
            policy = make_policy(
                name,
                encoder_strides=(2, 2, 1),
                sequence_length=SEQUENCE_LENGTH,
                image_loss_frame_fraction=fraction,
            ).train()
            optimizer = torch.optim.Adam(policy.parameters())
            train_step(policy, optimizer, batch)  # warm-up: oneDNN picks its kernels
            runs[fraction] = (policy, optimizer, [])
        for _ in range(rounds):
            for policy, optimizer, times in runs.values():
                start = time.perf_counter()
                train_step(policy, optimizer, batch)
                times.append(time.perf_counter() - start)
        every_frame = min(runs[1.0][2])
        for fraction, (_, _, times) in runs.items():
            best = min(times)
            print(
                f"quick preset, {name:<6} image loss on {fraction:>5.3f} of the frames: step {best * 1e3:6.0f} ms, "
                f"{BATCH_SIZE * SEQUENCE_LENGTH / best:5.0f} frames/s, {every_frame / best:.2f}x",
                flush=True,
            )


if __name__ == "__main__":
    main()
