"""How fast can this CPU run the convolutions of a training step at all? Each convolution of SARNN, timed alone.

    python benchmarks/bench_conv_layers.py            # the reference SARNN shapes, about 35 s on 2 cores
    python benchmarks/bench_conv_layers.py --quick    # the quick preset's shapes instead, about 25 s

bench_training.py measures whole optimiser steps against the fp32 matmul peak. This one takes every
convolution of the same step apart (forward, gradient of the input, gradient of the weight and bias, each by
oneDNN through PyTorch's own ops), in the channels-last layout training uses and in the contiguous one, over
the encoder chunk sizes given, and prints:
- per convolution and pass, the GFLOP/s of each layout and chunk;
- the time of all convolutions of one step as training runs them (channels-last, one layout for all passes),
  and with the fastest layout and chunk for every pass on its own, as a share of the fp32 matmul peak
  measured in the same run. The second is an upper bound for what re-ordering or re-batching oneDNN's work can
  give: it leaves out the layout conversions between passes, and everything a step does besides convolutions.
Synthetic inputs shaped like the recorded data (64x64 RGB), fp32.
"""

import argparse
import time

import torch
from bench_training import make_policy, matmul_peak_gflops, training_batch
from torch import nn
from torch.utils.flop_counter import conv_flop_count

from lerobot_tairnn.layers import ConvEncoder

LAYOUTS = {"channels-last": torch.channels_last, "contiguous": torch.contiguous_format}
PASSES = ("forward", "input grad", "weight grad")


def step_convolutions(strides: tuple[int, ...], sequence_length: int, batch_size: int) -> list[dict]:
    """Every convolution one training step of SARNN runs: module, input shape (all frames at once) and
    whether training needs the gradient of its input (not for a layer that reads the image itself)."""
    policy = make_policy("sarnn", encoder_strides=strides, sequence_length=sequence_length)
    first_layers = {id(m.net[0]) for m in policy.modules() if isinstance(m, ConvEncoder)}
    found: list[dict] = []

    def record(module, inputs, _output):
        found.append(
            dict(module=module, shape=tuple(inputs[0].shape), input_grad=id(module) not in first_layers)
        )

    convs = [m for m in policy.modules() if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d))]
    hooks = [m.register_forward_hook(record) for m in convs]
    # Under no_grad the layers run as plain modules (the fused training path calls oneDNN directly), so the
    # hooks see every convolution with the shapes training gives it.
    policy.train()
    with torch.no_grad():
        policy.forward(training_batch(batch_size, sequence_length))
    for hook in hooks:
        hook.remove()
    return found


def best_seconds(fn, repeats: int) -> float:
    fn()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def time_passes(conv: dict, frames: int, layout, repeats: int) -> dict[str, float | None]:
    """Seconds of each pass of `conv` on `frames` frames in `layout` (None: training does not run it)."""
    module = conv["module"]
    transposed = isinstance(module, nn.ConvTranspose2d)
    x = torch.rand(frames, *conv["shape"][1:]).contiguous(memory_format=layout)
    weight, bias = module.weight.detach(), module.bias.detach()
    geometry = (
        list(module.stride),
        list(module.padding),
        [1, 1],
        transposed,
        list(module.output_padding) if transposed else [0, 0],
        1,
    )
    y = torch.ops.aten.convolution(x, weight, bias, *geometry)
    grad = torch.rand_like(y)
    backward = torch.ops.aten.convolution_backward

    def weight_grad():
        # As training does it (fused_conv.py): a transposed convolution's bias gradient is summed directly,
        # PyTorch's own is many times slower on channels-last maps.
        _, grad_weight, grad_bias = backward(
            grad, x, weight, [bias.shape[0]], *geometry, [False, True, not transposed]
        )
        return grad_weight, grad.sum((0, 2, 3)) if transposed else grad_bias

    times = {
        "forward": best_seconds(lambda: torch.ops.aten.convolution(x, weight, bias, *geometry), repeats),
        "input grad": None,
        "weight grad": best_seconds(weight_grad, repeats),
    }
    if conv["input_grad"]:
        times["input grad"] = best_seconds(
            lambda: backward(grad, x, weight, [bias.shape[0]], *geometry, [True, False, False]), repeats
        )
    return times


def conv_flops(conv: dict) -> int:
    """FLOPs of one pass of `conv` over all its frames (each of the three passes does as many)."""
    module = conv["module"]
    transposed = isinstance(module, nn.ConvTranspose2d)
    with torch.no_grad():
        out_shape = module(torch.zeros(1, *conv["shape"][1:])).shape
    return conv_flop_count(
        list(conv["shape"]), list(module.weight.shape), [conv["shape"][0], *out_shape[1:]], transposed
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="the quick preset's shapes (strides 2,2,1)")
    parser.add_argument("--chunks", type=int, nargs="+", help="encoder chunk sizes in frames (0: all)")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.manual_seed(0)
    if args.quick:
        label, strides, sequence_length, batch_size, chunks = "quick preset", (2, 2, 1), 48, 8, (0, 64)
    else:
        label, strides, sequence_length, batch_size, chunks = "reference", (1, 1, 1), 24, 5, (0, 8, 40)
    chunks = tuple(args.chunks or chunks)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; SARNN, {label} shapes, fp32")
    peak = matmul_peak_gflops()
    print(f"fp32 matmul peak: {peak:.1f} GFLOP/s (again at the end; the best of the two is used)\n")

    convs = step_convolutions(strides, sequence_length, batch_size)
    header = f"{'convolution':<34} {'frames':>6} {'layout':<13} {'chunk':>5} " + " ".join(
        f"{p:>11}" for p in PASSES
    )
    print("GFLOP/s of each pass:")
    print(header)
    # seconds[(conv index, pass)] -> {(layout, chunk): seconds for all the conv's frames}
    seconds: dict[tuple[int, str], dict[tuple[str, int], float]] = {}
    total_flops = 0
    for index, conv in enumerate(convs):
        frames, flops = conv["shape"][0], conv_flops(conv)
        total_flops += flops * sum(1 for p in PASSES if p != "input grad" or conv["input_grad"])
        module = conv["module"]
        name = (
            f"{type(module).__name__} {module.in_channels}->{module.out_channels} "
            f"{conv['shape'][2]}x{conv['shape'][3]}"
        )
        for layout_name, layout in LAYOUTS.items():
            for chunk in chunks:
                size = frames if chunk <= 0 else min(chunk, frames)
                times = time_passes(conv, size, layout, args.repeats)
                cells = []
                for pass_name in PASSES:
                    if times[pass_name] is None:
                        cells.append(f"{'-':>11}")
                        continue
                    whole = times[pass_name] * frames / size  # the pass over every frame of the step
                    seconds.setdefault((index, pass_name), {})[(layout_name, chunk)] = whole
                    cells.append(f"{flops / whole / 1e9:>11.1f}")
                print(f"{name:<34} {frames:>6} {layout_name:<13} {chunk:>5} " + " ".join(cells), flush=True)
    peak = max(peak, matmul_peak_gflops())

    print(
        f"\nAll convolutions of one training step, {total_flops / 1e9:.1f} GFLOP, against {peak:.1f} GFLOP/s:"
    )
    for chunk in chunks:
        spent = sum(by_choice[("channels-last", chunk)] for by_choice in seconds.values())
        rate = total_flops / spent / 1e9
        print(
            f"  channels-last, chunk {chunk:>3} (training's layout): {spent * 1e3:7.1f} ms, "
            f"{rate:6.1f} GFLOP/s, {rate / peak:4.0%} of the peak"
        )
    best = sum(min(by_choice.values()) for by_choice in seconds.values())
    rate = total_flops / best / 1e9
    print(
        f"  fastest layout and chunk for every pass on its own:  {best * 1e3:7.1f} ms, {rate:6.1f} GFLOP/s, "
        f"{rate / peak:4.0%} of the peak (an upper bound: no layout conversions, nothing but convolutions)"
    )
    slowest = sorted(seconds.items(), key=lambda item: -min(item[1].values()))[:3]
    print("  the passes that take longest even so:")
    for (index, pass_name), by_choice in slowest:
        module = convs[index]["module"]
        (layout_name, chunk), spent = min(by_choice.items(), key=lambda item: item[1])
        print(
            f"    {type(module).__name__} {module.in_channels}->{module.out_channels} {pass_name}: "
            f"{spent * 1e3:.1f} ms ({layout_name}, chunk {chunk})"
        )


if __name__ == "__main__":
    main()
