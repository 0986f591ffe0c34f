"""Why `make demo` trains SARNN and TAIRNN side by side: optimiser steps/s of one run using every core
against one run per core at once, on the quick preset's shapes.

    python benchmarks/bench_parallel_training.py [--seconds 40] [--fp32]

Prints, for the same synthetic quick-preset batches (batch 8 x 48 steps, 64x64, strides 2,2,1):
In bfloat16 autocast as the quick preset trains (`--policy.use_amp=true`), or in fp32 with --fp32.
- one process, all cores: SARNN then TAIRNN, each alone (what training one after the other gets);
- one process per model at once, cores shared out evenly (what `make demo` does);
- the ratio of the two times to finish both models' steps. Data loading is not included.
"""

import argparse
import multiprocessing as mp
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_training import make_policy, train_step, training_batch  # noqa: E402

from lerobot_tairnn.training_jobs import cores as usable_cores  # noqa: E402


def steps_per_second(
    name: str, threads: int, seconds: float, amp: bool, start_at: float | None = None
) -> float:
    import torch

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    policy = make_policy(name)
    policy.train()
    optimizer = torch.optim.Adam(policy.parameters())
    batch = training_batch(8, 48)
    train_step(policy, optimizer, batch, amp)  # warm-up
    if start_at is not None:  # start timing together with the other process
        time.sleep(max(0.0, start_at - time.time()))
    steps, begin = 0, time.perf_counter()
    while time.perf_counter() - begin < seconds:
        train_step(policy, optimizer, batch, amp)
        steps += 1
    return steps / (time.perf_counter() - begin)


def _worker(name: str, threads: int, seconds: float, amp: bool, start_at: float, results) -> None:
    results[name] = steps_per_second(name, threads, seconds, amp, start_at)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=40.0, help="timed seconds per measurement")
    parser.add_argument("--fp32", action="store_true", help="train in fp32 instead of bfloat16 autocast")
    args = parser.parse_args()
    amp = not args.fp32
    cores = usable_cores()
    models = ("sarnn", "tairnn")
    print(f"{cores} cores; quick preset shapes, batch 8 x 48 steps, {'bf16 amp' if amp else 'fp32'}")

    alone = {name: steps_per_second(name, cores, args.seconds, amp) for name in models}
    for name, rate in alone.items():
        print(f"alone, {cores} threads:            {name:<6} {rate:5.2f} steps/s")

    threads = max(1, cores // len(models))
    ctx = mp.get_context("spawn")
    with ctx.Manager() as manager:
        results = manager.dict()
        start_at = time.time() + 15.0  # both have built their models and warmed up by then
        workers = [
            ctx.Process(target=_worker, args=(name, threads, args.seconds, amp, start_at, results))
            for name in models
        ]
        for worker in workers:
            worker.start()
        for worker in workers:
            worker.join()
        together = dict(results)
    for name in models:
        print(f"side by side, {threads} thread(s) each: {name:<6} {together[name]:5.2f} steps/s")

    # Time to finish the same number of steps for each model.
    sequential = sum(1.0 / alone[name] for name in models)
    parallel = max(1.0 / together[name] for name in models)
    print(f"both models, one after the other: {sequential:.2f} s per step of each")
    print(f"both models, side by side:        {parallel:.2f} s per step of each")
    print(f"side by side is {sequential / parallel:.2f}x faster")


if __name__ == "__main__":
    main()
