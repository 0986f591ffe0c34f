"""Input augmentation: each perturbation does what its config field says."""

import torch

from lerobot_tairnn.augment import AugmentationConfig, augment_images, shift_hue


def test_hue_shift_keeps_grey_and_luma_and_a_full_turn_is_identity():
    torch.manual_seed(0)
    images = torch.rand(4, 3, 8, 8)
    luma = torch.tensor([0.299, 0.587, 0.114]).view(1, 3, 1, 1)
    shifted = shift_hue(images, torch.tensor([0.1, -0.1, 0.25, 0.5]))
    assert torch.allclose((shifted * luma).sum(1), (images * luma).sum(1), atol=1e-5)
    assert (shifted - images).abs().max() > 0.05
    grey = torch.full((1, 3, 4, 4), 0.4)
    assert torch.allclose(shift_hue(grey, torch.tensor([0.3])), grey, atol=1e-6)
    assert torch.allclose(shift_hue(images, torch.ones(4)), images, atol=1e-5)


def test_red_turns_towards_green_or_blue_under_a_third_of_a_turn():
    red = torch.zeros(1, 3, 2, 2)
    red[:, 0] = 0.8
    shifted = shift_hue(red, torch.tensor([1 / 3]))
    assert shifted[0, 0].mean() < 0.5 * red[0, 0].mean()


def only(**fields) -> AugmentationConfig:
    """Every perturbation off except `fields`."""
    off = dict(
        brightness=0.0,
        contrast=(1.0, 1.0),
        saturation=(1.0, 1.0),
        hue=0.0,
        pixel_noise_std=0.0,
        erasing_prob=0.0,
    )
    return AugmentationConfig(**{**off, **fields})


def test_disabled_perturbations_leave_frames_unchanged():
    images = torch.rand(3, 3, 16, 16)
    assert torch.allclose(augment_images(images, only()), images, atol=1e-6)
    out = augment_images(images, only(hue=0.2))
    assert out.shape == images.shape and 0.0 <= out.min() and out.max() <= 1.0
    assert not torch.allclose(out, images, atol=1e-3)
