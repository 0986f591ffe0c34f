"""Training steps with glibc's default malloc against `keep_freed_cpu_memory` (the policies' default).

The setting is process-wide and cannot be undone, so each measurement runs in a fresh child process, the two
settings alternating round by round (the machines are shared and noisy: compare the ratios of one run).
Each child times optimiser steps on synthetic batches (bench_training's shapes, bf16 amp as the quick preset
trains) and prints frames/s; the parent prints the median of each setting and their ratio.

    python benchmarks/bench_cpu_memory.py              # 4 rounds, about 3 minutes on 2 cores
    python benchmarks/bench_cpu_memory.py --rounds 2
"""

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

CASES = {
    "SARNN, quick shapes": dict(name="sarnn", encoder_strides=(2, 2, 1), sequence_length=48, batch_size=8),
    "TAIRNN, quick shapes": dict(name="tairnn", encoder_strides=(2, 2, 1), sequence_length=48, batch_size=8),
    "SARNN, reference shapes": dict(
        name="sarnn", encoder_strides=(1, 1, 1), sequence_length=24, batch_size=5
    ),
}


def child(case: str, keep: bool, steps: int) -> None:
    sys.path.insert(0, str(Path(__file__).parent))
    import torch
    from bench_training import make_policy, train_step, training_batch

    spec = dict(CASES[case])
    name, batch_size = spec.pop("name"), spec.pop("batch_size")
    torch.manual_seed(0)
    policy = make_policy(name, keep_freed_cpu_memory=keep, **spec)
    policy.train()
    optimizer = torch.optim.Adam(policy.parameters())
    batch = training_batch(batch_size, spec["sequence_length"])
    for _ in range(2):
        train_step(policy, optimizer, batch, amp=True)
    times = []
    for _ in range(steps):
        start = time.perf_counter()
        train_step(policy, optimizer, batch, amp=True)
        times.append(time.perf_counter() - start)
    print(batch_size * spec["sequence_length"] / statistics.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--steps", type=int, default=6, help="timed optimiser steps per child")
    parser.add_argument("--child", nargs=2, metavar=("CASE", "KEEP"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child[0], args.child[1] == "1", args.steps)
        return
    print(f"{'case':<26} {'glibc default':>14} {'keep freed':>11} {'ratio':>6}  (median frames/s, bf16 amp)")
    for case in CASES:
        rates = {False: [], True: []}
        for _ in range(args.rounds):
            for keep in (False, True):
                out = subprocess.run(
                    [sys.executable, __file__, "--steps", str(args.steps), "--child", case, str(int(keep))],
                    check=True,
                    capture_output=True,
                    text=True,
                ).stdout
                rates[keep].append(float(out.split()[-1]))
        default, kept = statistics.median(rates[False]), statistics.median(rates[True])
        print(f"{case:<26} {default:>14.0f} {kept:>11.0f} {kept / default:>5.2f}x", flush=True)


if __name__ == "__main__":
    main()
