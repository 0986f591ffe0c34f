"""The fused convolution + LeakyReLU that training uses on the CPU computes what the plain layers compute."""

import pytest
import torch

from lerobot_tairnn import fused_conv
from lerobot_tairnn.layers import ConvEncoder, ImageDecoder

pytestmark = pytest.mark.skipif(
    not fused_conv.fused_kernel_available(), reason="this PyTorch build has no oneDNN fused convolutions"
)


def outputs_and_gradients(module, inputs, fused: bool, monkeypatch, amp: bool = False):
    calls = []
    original = fused_conv.ConvLeakyReLUFunction.apply
    module.zero_grad()
    x = inputs.clone().requires_grad_(True)
    with monkeypatch.context() as patch:
        patch.setattr(fused_conv.ConvLeakyReLUFunction, "apply", lambda *a: calls.append(1) or original(*a))
        with fused_conv.fusion(fused), torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):
            out = module(x)
    weights = torch.linspace(-1.0, 1.0, out.numel()).view_as(out)  # both signs of every LeakyReLU slope
    (out.float() * weights).sum().backward()
    kernel = fused_conv.fused_kernel_available(torch.bfloat16 if amp else torch.float32)
    assert len(calls) == (len(module.net) // 2 if fused and kernel else 0)
    return [out.detach().float(), x.grad, *[p.grad.clone() for p in module.parameters()]]


def relative_errors(a, b):
    return [((x - y).norm() / y.norm()).item() for x, y in zip(a, b, strict=True)]


@pytest.mark.parametrize("strides", [(1, 1, 1), (2, 2, 1)])
def test_fused_layers_match_the_plain_ones_in_value_and_gradient(strides, monkeypatch):
    torch.manual_seed(0)
    encoder = ConvEncoder((16, 32), 6, strides)
    images = torch.rand(3, 3, 64, 64)
    decoder = ImageDecoder(6, (16, 32), strides)
    features = torch.randn(3, *encoder(images).shape[1:])
    for module, inputs in ((encoder, images), (decoder, features)):
        exact = outputs_and_gradients(module, inputs, False, monkeypatch)
        fused = outputs_and_gradients(module, inputs, True, monkeypatch)
        assert max(relative_errors(fused, exact)) < 1e-5  # fp32: the same kernels, sums in another order
        # In bfloat16 both round everywhere; the fused layers are no farther from fp32 than the plain ones.
        plain_bf16 = relative_errors(outputs_and_gradients(module, inputs, False, monkeypatch, True), exact)
        fused_bf16 = relative_errors(outputs_and_gradients(module, inputs, True, monkeypatch, True), exact)
        if not fused_conv.fused_kernel_available(torch.bfloat16):
            assert fused_bf16 == plain_bf16  # no oneDNN bfloat16 path on this CPU: the plain layers ran
        assert max(fused_bf16) < 0.1  # the image gradient: about 6 % either way, through three layers
        assert all(f < 1.5 * p + 1e-3 for f, p in zip(fused_bf16, plain_bf16, strict=True))
        assert all(p.grad.dtype == torch.float32 for p in module.parameters())


def test_inference_and_other_padding_run_the_plain_layers(monkeypatch):
    torch.manual_seed(0)
    images = torch.rand(2, 3, 64, 64)
    encoder = ConvEncoder((16, 32), 6, (1, 1, 1))
    with torch.no_grad():
        expected = encoder.net(images.contiguous(memory_format=torch.channels_last))
        monkeypatch.setattr(fused_conv.ConvLeakyReLUFunction, "apply", None)  # would fail if called
        assert torch.equal(encoder(images), expected)  # evaluations are unchanged bit for bit
    replicate = ConvEncoder((16, 32), 6, (1, 1, 1), padding_mode="replicate")
    replicate(images).sum().backward()
    assert all(p.grad is not None for p in replicate.parameters())
