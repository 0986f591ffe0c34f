"""Input augmentation of the reference SARNN, batched on tensors (inputs only; targets stay clean)."""

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass
class AugmentationConfig:
    """Random input perturbations applied during training only.

    Args:
        enable: apply any augmentation at all.
        brightness: images are scaled by a factor drawn from [1 - brightness, 1 + brightness].
        contrast: range of the contrast factor (blend with the image mean).
        saturation: range of the saturation factor (blend with the grey image).
        hue: hue shifts drawn from [-hue, hue] turns (a rotation of the chroma plane, which keeps the luma).
            The reference uses a small one; 0 here because the quick preset was tuned without it.
        pixel_noise_std: std of Gaussian pixel noise, on the [0, 1] image scale.
        erasing_prob: probability that a random rectangle of a frame is replaced by noise.
        state_noise_std: std of Gaussian noise on the normalised state input (LeRobot's MIN_MAX maps the
            data range to [-1, 1], so the reference's 0.1 on a [0, 1] range is 0.2 here).
        state_noise_in_attention: the attention generator sees the noisy state too. Only TAIRNN's attention
            reads the state (its queries come from the end-effector position); False gives it the measured
            state, as at evaluation, and keeps the noise on the LSTM's state input.
        point_noise_std: std of Gaussian noise on the attention points the LSTM reads (x and y as fractions
            of the image), drawn afresh per frame. The attention-point loss keeps the clean points as its
            targets. The LSTM learns where to go from where the points lie, and 15 demonstrations give it 15
            sphere positions to learn that from. Noise on the points asks it for the same action from nearby
            points, as the state noise does for nearby states. 0 (off) is the default.
    """

    enable: bool = True
    brightness: float = 0.4
    contrast: tuple[float, float] = (0.6, 1.4)
    saturation: tuple[float, float] = (0.6, 1.4)
    hue: float = 0.0
    pixel_noise_std: float = 0.02
    erasing_prob: float = 0.3
    state_noise_std: float = 0.2
    state_noise_in_attention: bool = True
    point_noise_std: float = 0.0

    def __post_init__(self):
        if self.point_noise_std < 0:
            raise ValueError(
                f"--policy.augmentation.point_noise_std must be 0 or more, got {self.point_noise_std}"
            )


def _uniform(n: int, low: float, high: float, like: Tensor) -> Tensor:
    return torch.empty(n, 1, 1, 1, device=like.device, dtype=like.dtype).uniform_(low, high)


# RGB -> YIQ (NTSC): Y is the luma, (I, Q) the chroma plane a hue shift rotates.
_RGB_TO_YIQ = torch.tensor([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])


def shift_hue(images: Tensor, turns: Tensor) -> Tensor:
    """Rotate the hue of frames (N, 3, H, W) by `turns` (N,) of a full circle, keeping their luma."""
    to_yiq = _RGB_TO_YIQ.to(images)
    angle = 2 * torch.pi * turns
    cos, sin = angle.cos(), angle.sin()
    rotation = torch.zeros(len(turns), 3, 3, device=images.device, dtype=images.dtype)
    rotation[:, 0, 0] = 1.0
    rotation[:, 1, 1], rotation[:, 1, 2] = cos, -sin
    rotation[:, 2, 1], rotation[:, 2, 2] = sin, cos
    transform = torch.linalg.inv(to_yiq) @ rotation @ to_yiq  # (N, 3, 3) in RGB
    return torch.einsum("nij,njhw->nihw", transform, images)


def augment_images(images: Tensor, cfg: AugmentationConfig) -> Tensor:
    """Colour jitter (brightness, contrast, saturation, hue), pixel noise and random erasing of a batch of
    frames (N, 3, H, W) in [0, 1]."""
    n, _, height, width = images.shape
    x = images * _uniform(n, 1 - cfg.brightness, 1 + cfg.brightness, images)
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = mean + (x - mean) * _uniform(n, *cfg.contrast, images)
    grey = x.mean(dim=1, keepdim=True)
    x = grey + (x - grey) * _uniform(n, *cfg.saturation, images)
    if cfg.hue > 0:
        x = shift_hue(x, torch.empty(n, device=x.device, dtype=x.dtype).uniform_(-cfg.hue, cfg.hue))
    x = x + torch.randn_like(x) * cfg.pixel_noise_std
    if cfg.erasing_prob > 0:
        # One rectangle per erased frame, 2-20 % of the area, filled with uniform noise.
        area = torch.empty(n, device=x.device).uniform_(0.02, 0.2) * height * width
        aspect = torch.empty(n, device=x.device).uniform_(0.3, 3.3)
        h = (area * aspect).sqrt().clamp(1, height)
        w = (area / aspect).sqrt().clamp(1, width)
        top = torch.rand(n, device=x.device) * (height - h)
        left = torch.rand(n, device=x.device) * (width - w)
        rows = torch.arange(height, device=x.device).view(1, height, 1)
        cols = torch.arange(width, device=x.device).view(1, 1, width)
        inside = (
            (rows >= top.view(n, 1, 1))
            & (rows < (top + h).view(n, 1, 1))
            & (cols >= left.view(n, 1, 1))
            & (cols < (left + w).view(n, 1, 1))
        )
        erase = (torch.rand(n, device=x.device) < cfg.erasing_prob).view(n, 1, 1) & inside
        x = torch.where(erase.unsqueeze(1), torch.rand_like(x), x)
    return x.clamp(0.0, 1.0)
