"""Training speed with each convolution fused with its LeakyReLU (lerobot_tairnn/fused_conv.py) against the
plain layers, side by side in one process.

    python benchmarks/bench_fused_conv.py            # about 4 minutes on 2 cores
    python benchmarks/bench_fused_conv.py --quick    # fewer rounds

For each case two identical policies (same seed) take optimiser steps on the same synthetic batch, one with
the fusion and one without, alternating round by round so that both see the same load on the shared cores;
prints the frames/s of each round and the ratio of the sums. Synthetic batches as in bench_training.py.
"""

import argparse

import torch
from bench_training import best_step_seconds, make_policy, train_step, training_batch

from lerobot_tairnn.cpu_memory import keep_freed_memory
from lerobot_tairnn.fused_conv import fused_kernel_available, fusion

CASES = (  # (label, model, encoder strides, sequence length, batch, bf16 amp)
    ("reference shapes", "sarnn", (1, 1, 1), 24, 5, True),
    ("reference shapes", "sarnn", (1, 1, 1), 24, 5, False),
    ("reference shapes", "tairnn", (1, 1, 1), 24, 5, True),
    ("quick preset", "sarnn", (2, 2, 1), 48, 8, True),
    ("quick preset", "tairnn", (2, 2, 1), 48, 8, True),
    ("quick preset", "sarnn", (2, 2, 1), 48, 8, False),  # what a CPU without bfloat16 instructions trains
    ("quick preset", "tairnn", (2, 2, 1), 48, 8, False),
)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="fewer rounds")
    args = parser.parse_args()
    if not fused_kernel_available():
        raise SystemExit(
            "this PyTorch build has no oneDNN fused convolutions: training runs the plain layers"
        )
    keep_freed_memory()  # what a policy built on the CPU does (lerobot_tairnn/cpu_memory.py)
    rounds = 2 if args.quick else 3
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; best of 3 steps per round")
    for label, model, strides, steps, batch_size, amp in CASES:
        if amp and not fused_kernel_available(torch.bfloat16):
            print(f"{label:<17} {model:<6} bf16 amp: skipped, this CPU has no oneDNN bfloat16 convolution")
            continue
        batch = training_batch(batch_size, steps)
        runs = {}
        for fused in (False, True):
            torch.manual_seed(0)
            policy = make_policy(model, encoder_strides=strides, sequence_length=steps)
            policy.train()
            optimizer = torch.optim.Adam(policy.parameters())
            with fusion(fused):
                for _ in range(2):  # warm-up: oneDNN picks its kernels
                    train_step(policy, optimizer, batch, amp)
            runs[fused] = (policy, optimizer, [])
        for _ in range(rounds):
            for fused in (False, True):
                policy, optimizer, fps = runs[fused]
                with fusion(fused):
                    fps.append(batch_size * steps / best_step_seconds(policy, optimizer, batch, amp, 3))
        plain, fused = runs[False][2], runs[True][2]
        print(
            f"{label:<17} {model:<6} {'bf16 amp' if amp else 'fp32':>8}: frames/s plain "
            f"{' / '.join(f'{v:.0f}' for v in plain)}, fused {' / '.join(f'{v:.0f}' for v in fused)}: "
            f"{sum(fused) / sum(plain):.2f}x",
            flush=True,
        )


if __name__ == "__main__":
    main()
