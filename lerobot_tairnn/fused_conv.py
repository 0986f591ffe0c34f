"""Convolution + LeakyReLU in one oneDNN pass, for training on the CPU.

On the reference SARNN shapes the LeakyReLU after each convolution is a memory-bound pass over the largest
activations (up to 28 MB per layer for a batch of 120 frames), and in bfloat16 it took about as long as the
convolution before it (torch.profiler: a sixth of a training step). oneDNN can apply it while the convolution
writes its output (a post-op: PyTorch's `mkldnn::_convolution_pointwise`, which inductor uses for the same
fusion), so the pass goes away. The backward is PyTorch's own: LeakyReLU's gradient from the saved output
(the slope is positive, so the output has the input's sign), then `convolution_backward`, except for the bias
gradient of a transposed convolution, which is summed directly (see `backward`).

Used only while autograd records (training): under no_grad (select_action, the evaluators) the layers run as
plain modules, so evaluations are not changed by it at all. In fp32 the fused forward equals the plain one bit
for bit; in bfloat16 it rounds once instead of twice, which moves the negative outputs by up to one bfloat16
step. Elsewhere (another device, a padding mode other than zeros, a PyTorch build or CPU without the oneDNN op
for the dtype) the plain modules run.
"""

import contextlib
import functools

import torch
from torch import Tensor, nn

_enabled = True


@contextlib.contextmanager
def fusion(enabled: bool):
    """Turn the fused layers on or off inside the block (benchmarks compare the two)."""
    global _enabled
    previous, _enabled = _enabled, enabled
    try:
        yield
    finally:
        _enabled = previous


class ConvLeakyReLUFunction(torch.autograd.Function):
    """leaky_relu(conv(x, weight, bias)) with oneDNN's fused kernel; 2-D, groups 1, dilation 1."""

    @staticmethod
    def forward(ctx, x, weight, bias, stride, padding, output_padding, transposed, slope):
        if transposed:
            y = torch.ops.mkldnn._convolution_transpose_pointwise(
                x, weight, bias, padding, output_padding, stride, [1, 1], 1, "leaky_relu", [slope], ""
            )
        else:
            y = torch.ops.mkldnn._convolution_pointwise(
                x, weight, bias, padding, stride, [1, 1], 1, "leaky_relu", [slope], ""
            )
        ctx.save_for_backward(x, weight, y)
        ctx.geometry = (stride, padding, output_padding, transposed, slope, bias.shape[0])
        return y

    @staticmethod
    def backward(ctx, grad):
        x, weight, y = ctx.saved_tensors
        stride, padding, output_padding, transposed, slope, channels = ctx.geometry
        need_x, need_weight, need_bias = ctx.needs_input_grad[:3]
        grad = torch.ops.aten.leaky_relu_backward(grad, y, slope, True)
        # PyTorch's bias gradient of a transposed convolution took 25 ms here on bfloat16 channels-last maps
        # (6 -> 32 channels, 120 frames of 60x60), against 1.2 ms for the same sum as a plain reduction.
        grad_x, grad_weight, grad_bias = torch.ops.aten.convolution_backward(
            grad,
            x,
            weight,
            [channels],
            stride,
            padding,
            [1, 1],
            transposed,
            output_padding,
            1,
            [need_x, need_weight, need_bias and not transposed],
        )
        if need_bias and transposed:
            grad_bias = grad.sum((0, 2, 3))
        return grad_x, grad_weight, grad_bias, None, None, None, None, None


@functools.cache
def fused_kernel_available(dtype: torch.dtype = torch.float32) -> bool:
    """Whether this PyTorch build has oneDNN's fused convolutions for `dtype` on this CPU (tried once on a
    tiny input). oneDNN's bfloat16 path needs AVX512BW/VL/DQ or AVX-NE-CONVERT: on an AVX2-only CPU (an
    AMD EPYC here) it raises, while PyTorch's plain bfloat16 convolutions still run."""
    try:
        x, w, b = (torch.zeros(shape, dtype=dtype) for shape in ((1, 1, 3, 3), (1, 1, 1, 1), (1,)))
        with torch.autocast("cpu", enabled=False), torch.no_grad():
            torch.ops.mkldnn._convolution_pointwise(
                x, w, b, [0, 0], [1, 1], [1, 1], 1, "leaky_relu", [0.1], ""
            )
            torch.ops.mkldnn._convolution_transpose_pointwise(
                x, w, b, [0, 0], [0, 0], [1, 1], [1, 1], 1, "leaky_relu", [0.1], ""
            )
        return True
    except (AttributeError, RuntimeError, NotImplementedError, TypeError):
        return False


def fusable(conv: nn.Module, x: Tensor, dtype: torch.dtype) -> bool:
    return (
        _enabled
        and torch.is_grad_enabled()
        and x.device.type == "cpu"
        and isinstance(conv, (nn.Conv2d, nn.ConvTranspose2d))
        and conv.padding_mode == "zeros"
        and conv.groups == 1
        and tuple(conv.dilation) == (1, 1)
        and conv.bias is not None
        and fused_kernel_available(dtype)
    )


def conv_leaky_relu(conv: nn.Module, activation: nn.LeakyReLU, x: Tensor) -> Tensor:
    """`activation(conv(x))`, fused on the CPU while training (see the module docstring)."""
    # What autocast would do for conv2d: run it in the autocast dtype. The casts are recorded by autograd,
    # so the gradients reach the fp32 parameters.
    dtype = torch.get_autocast_dtype("cpu") if torch.is_autocast_enabled("cpu") else x.dtype
    if not fusable(conv, x, dtype):
        return activation(conv(x))
    transposed = isinstance(conv, nn.ConvTranspose2d)
    with torch.autocast("cpu", enabled=False):
        return ConvLeakyReLUFunction.apply(
            x.to(dtype),
            conv.weight.to(dtype),
            conv.bias.to(dtype),
            list(conv.stride),
            list(conv.padding),
            list(conv.output_padding) if transposed else [0, 0],
            transposed,
            float(activation.negative_slope),
        )


def run_conv_leaky_relu_layers(net: nn.Sequential, x: Tensor) -> Tensor:
    """A Sequential of (convolution, LeakyReLU) pairs, each pair through `conv_leaky_relu`."""
    layers = list(net)
    for conv, activation in zip(layers[0::2], layers[1::2], strict=True):
        x = conv_leaky_relu(conv, activation, x)
    return x
