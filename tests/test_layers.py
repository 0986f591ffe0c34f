"""The shared building blocks, on inputs with known answers."""

import json
import math
from pathlib import Path

import pytest
import torch

from lerobot_tairnn.layers import (
    CameraFrameTransform,
    ConvEncoder,
    HeatmapGenerator,
    ImageDecoder,
    SpatialSoftArgmax,
    StateQueriedCrossAttention,
    decoder_output_size,
    encoder_output_size,
    expected_coordinates,
    quaternion_to_rotation_matrix,
    xavier_init,
)

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def test_soft_argmax_of_a_peaked_map_finds_the_peak():
    logits = torch.zeros(1, 2, 11, 21)
    logits[0, 0, 5, 20] = 10.0  # row 5 of 0..10 -> y 0.5, column 20 of 0..20 -> x 1.0
    logits[0, 1, 0, 0] = 10.0
    points, maps = SpatialSoftArgmax(temperature=1e-3)(logits)
    assert torch.allclose(points[0, 0], torch.tensor([1.0, 0.5]), atol=1e-4)
    assert torch.allclose(points[0, 1], torch.tensor([0.0, 0.0]), atol=1e-4)
    assert torch.allclose(maps.sum(dim=(-1, -2)), torch.ones(1, 2))


def test_soft_argmax_of_a_uniform_map_is_the_centre():
    maps = torch.full((3, 4, 8, 8), 1 / 64)
    assert torch.allclose(expected_coordinates(maps), torch.full((3, 4, 2), 0.5), atol=1e-6)


def test_a_grid_first_built_during_an_evaluation_still_trains():
    # lerobot-train's periodic rollouts run the policy under inference mode before training goes on; the
    # soft-argmax's cached coordinate grid must not become an inference tensor autograd cannot save.
    with torch.inference_mode():
        expected_coordinates(torch.full((1, 1, 5, 7), 1 / 35))
    logits = torch.randn(2, 3, 5, 7, requires_grad=True)
    expected_coordinates(torch.softmax(logits.flatten(-2), -1).view_as(logits)).sum().backward()
    assert logits.grad is not None


def test_heatmap_peaks_at_the_point():
    generator = HeatmapGenerator(9, 17, heatmap_size=0.01)
    heatmaps = generator(torch.tensor([[[0.25, 0.75]]]))
    row, col = divmod(int(heatmaps[0, 0].argmax()), 17)
    assert (row, col) == (6, 4)
    assert heatmaps.max() == pytest.approx(1.0)


def test_heatmap_then_soft_argmax_recovers_the_point():
    generator = HeatmapGenerator(32, 32, heatmap_size=0.005)
    point = torch.tensor([[[0.3, 0.6]]])
    heatmaps = generator(point)
    assert torch.allclose(
        expected_coordinates(heatmaps / heatmaps.sum(dim=(-1, -2), keepdim=True)), point, atol=0.02
    )


def test_camera_transform_of_a_known_pose():
    # Camera 0.5 m above the origin looking straight down (OpenCV axes: z down = optical axis, x right, y
    # towards -y of the base): a 180-degree turn about the base x axis.
    transform = CameraFrameTransform([0.0, 0.0, 0.5, 0.0, 1.0, 0.0, 0.0])
    points = torch.tensor([[0.0, 0.0, 0.0], [0.1, 0.2, 0.1]])
    expected = torch.tensor([[0.0, 0.0, 0.5], [0.1, -0.2, 0.4]])
    assert torch.allclose(transform(points), expected, atol=1e-6)


def test_camera_transform_inverts_a_rotated_pose():
    angle = math.radians(30)
    quaternion = torch.tensor([math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)])
    rotation = quaternion_to_rotation_matrix(quaternion)
    position = torch.tensor([0.1, -0.2, 0.3])
    transform = CameraFrameTransform([*position.tolist(), *quaternion.tolist()])
    in_camera = torch.tensor([[0.05, 0.02, 0.4]])
    in_base = in_camera @ rotation.T + position
    assert torch.allclose(transform(in_base), in_camera, atol=1e-6)


@pytest.mark.parametrize("strides", [(1, 1, 1), (2, 2, 1), (2, 1, 1)])
def test_encoder_and_decoder_sizes_mirror(strides):
    encoder = ConvEncoder((16, 32), 6, strides)
    decoder = ImageDecoder(6, (16, 32), strides)
    features = encoder(torch.rand(2, 3, 64, 64))
    side = encoder_output_size(64, strides)
    assert features.shape == (2, 6, side, side)
    assert decoder(features).shape == (2, 3, 64, 64)
    assert decoder_output_size(side, strides) == 64


@pytest.mark.parametrize("padding_mode, border_differs", [("zeros", True), ("replicate", False)])
def test_zero_padding_marks_the_border_and_replicate_padding_does_not(padding_mode, border_differs):
    torch.manual_seed(0)
    encoder = ConvEncoder((8,), 4, (2, 2), padding_mode)
    features = encoder(torch.full((1, 3, 32, 32), 0.5))  # a uniform frame: no content anywhere
    border_gap = (features[..., 0, :] - features[..., 4, 4:5]).abs().max()
    assert bool(border_gap > 1e-4) is border_differs


def test_reference_geometry_is_58x58():
    assert encoder_output_size(64, (1, 1, 1)) == 58


def _cross_attention(
    position_std,
    key_layer_norm=True,
    key_norm_axes="token",
    query_std=10.0,
    point_temperature=None,
    query_position="end_effector",
):
    torch.manual_seed(0)
    return StateQueriedCrossAttention(
        ConvEncoder((8,), 16, (2, 1)),
        token_dim=16,
        map_shape=(encoder_output_size(32, (2, 1)),) * 2,
        num_points=4,
        camera_transform=CameraFrameTransform([0.0, 0.0, 0.5, 0.0, 1.0, 0.0, 0.0]),
        position_center_camera=torch.zeros(3),
        position_scale_m=0.05,
        query_init_logit_std=query_std,
        query_position_init_logit_std=position_std,
        key_layer_norm=key_layer_norm,
        key_norm_axes=key_norm_axes,
        point_temperature=point_temperature,
        query_position=query_position,
    )


@pytest.mark.parametrize("position_std", [2.0, 5.0])
def test_query_position_init_sets_the_spread_of_the_position_dependent_logits(position_std):
    attention = _cross_attention(position_std)
    keys = attention.keys(torch.rand(64, 3, 32, 32))
    # A camera-frame offset of one position_scale_m (the camera looks down, so base x is camera x).
    moved = torch.tensor([[0.05, 0.0, 0.5]]).expand(64, 3)
    centre = torch.tensor([[0.0, 0.0, 0.5]]).expand(64, 3)
    shift = (attention.queries(moved) - attention.queries(centre)) @ keys.transpose(1, 2) * attention.scale
    assert shift.std().item() == pytest.approx(position_std, rel=0.2)


def test_default_query_init_leaves_the_maps_nearly_blind_to_the_position():
    # Why the option exists: at Xavier scale the position part of the logits is tiny beside the bias part.
    image = torch.rand(1, 3, 32, 32)
    centre, moved = torch.tensor([[0.0, 0.0, 0.5]]), torch.tensor([[0.05, 0.0, 0.5]])

    def point_shift(attention):
        return (attention(image, moved)[0] - attention(image, centre)[0]).abs().max().item()

    assert point_shift(_cross_attention(None)) < 0.05
    assert point_shift(_cross_attention(5.0)) > 0.05


def test_a_constant_query_position_leaves_only_the_bias():
    image = torch.rand(2, 3, 32, 32)
    positions = torch.tensor([[0.0, 0.0, 0.5], [0.04, -0.03, 0.45]])
    sighted = _cross_attention(5.0)(image[:1].expand(2, -1, -1, -1), positions)
    blind = _cross_attention(5.0, query_position="constant")(image[:1].expand(2, -1, -1, -1), positions)
    assert not torch.allclose(sighted[0][0], sighted[0][1])
    assert torch.equal(blind[0][0], blind[0][1]) and torch.equal(blind[1][0], blind[1][1])
    # The queries are the bias: what the paper's queries give for a tool at the centre of the data's positions.
    assert torch.allclose(blind[1][0], sighted[1][0])
    with pytest.raises(ValueError, match="query_position must be one of"):
        _cross_attention(None, query_position="tool")


def test_logit_spread_separates_the_position_part_from_the_bias_part():
    image, positions = torch.rand(8, 3, 32, 32), torch.rand(8, 3) * 0.05 + torch.tensor([0.0, 0.0, 0.5])
    blind_position, blind_bias = _cross_attention(None).logit_spread(image, positions)
    sighted_position, sighted_bias = _cross_attention(5.0).logit_spread(image, positions)
    assert blind_position.shape == blind_bias.shape == (4,)
    assert (blind_position < 0.1 * blind_bias).all()
    assert torch.allclose(blind_bias, sighted_bias)  # same seed, same bias and keys
    assert (sighted_position > 5 * blind_position).all()


def test_paper_preset_query_bias_starts_the_maps_soft_and_a_spread_of_10_starts_them_peaked():
    # With the paper's per-token LayerNorm a spread of 10 puts each map's mass on one arbitrary token at the
    # start; those maps locked there when trained on 45 or 135 demonstrations, so the paper preset uses 1.
    preset = json.loads((CONFIGS / "train_tairnn_paper.json").read_text())["policy"]
    assert preset["key_layer_norm"] is True
    image, position = torch.rand(8, 3, 32, 32), torch.tensor([[0.0, 0.0, 0.5]]).expand(8, 3)
    soft = _cross_attention(None, query_std=preset["query_init_logit_std"])(image, position)[1]
    peaked = _cross_attention(None, query_std=10.0)(image, position)[1]
    tokens = soft[0, 0].numel()
    assert soft.flatten(-2).max(-1).values.max().item() < 20 / tokens
    assert peaked.flatten(-2).max(-1).values.median().item() > 0.5


def test_keys_lose_the_token_magnitude_only_with_layer_norm():
    # With zero conv biases (the reference init) and no positional encoding, a frame twice as bright gives
    # tokens twice as large; per-token layer norm removes that scale, keys without it keep it.
    image = torch.rand(2, 3, 32, 32)
    normed, raw = _cross_attention(None), _cross_attention(None, key_layer_norm=False)
    for attention in (normed, raw):
        xavier_init(attention.token_encoder)
        with torch.no_grad():
            attention.positional_encoding.zero_()
    assert torch.allclose(normed.keys(2 * image), normed.keys(image), atol=1e-2)  # up to LayerNorm eps
    assert torch.allclose(raw.keys(2 * image), 2 * raw.keys(image), atol=1e-5)
    assert not torch.allclose(raw.keys(2 * image), raw.keys(image), atol=1e-2)


def test_image_layer_norm_keeps_which_tokens_respond_more():
    # Both norms give keys of unit scale whatever the brightness; only the per-token one makes every key
    # equally long, so only the per-image one lets a strongly responding token stand out in the logits.
    image = torch.rand(2, 3, 32, 32)
    per_token, per_image = _cross_attention(None), _cross_attention(None, key_norm_axes="image")
    for attention in (per_token, per_image):
        with torch.no_grad():
            attention.positional_encoding.zero_()
        keys = attention.keys(image)
        assert keys.pow(2).mean().item() == pytest.approx(1.0, rel=0.05)
    assert per_token.keys(image).norm(dim=-1).std().item() < 0.01  # up to LayerNorm eps
    assert per_image.keys(image).norm(dim=-1).std().item() > 0.1
    xavier_init(per_image.token_encoder)  # zero conv biases: tokens scale with the image
    assert torch.allclose(per_image.keys(2 * image), per_image.keys(image), atol=1e-3)


def test_point_temperature_puts_the_point_on_the_maps_strongest_peak():
    # A map with a strong peak in one corner and a weaker one in the opposite corner: its centroid lies
    # between them, the soft-argmax of the map (SARNN's layer, temperature 0.01) at the strong one.
    centroid, sharpened = _cross_attention(None), _cross_attention(None, point_temperature=0.01)
    side = centroid.map_shape[0]
    with torch.no_grad():
        for attention in (centroid, sharpened):
            attention.query_weight.zero_()
            attention.query_bias.zero_()
            attention.query_bias[:, 0] = 1.0
    tokens = torch.full((1, side * side, 16), 0.0)
    tokens[0, 0, 0], tokens[0, -1, 0] = 30.0, 28.0  # logits 7.5 and 7.0 after the 1 / sqrt(16) scale
    position = torch.tensor([[0.0, 0.0, 0.5]])
    points_c, maps_c = centroid.attention_maps(tokens, position)
    points_s, maps_s = sharpened.attention_maps(tokens, position)
    assert torch.equal(maps_c, maps_s)  # the maps (what Fig. 8 draws) are the same
    assert ((points_c[0] - 0.5).abs() < 0.2).all()  # between the corners (0, 0) and (1, 1)
    assert torch.allclose(points_s[0], torch.zeros(4, 2), atol=0.02)  # at the strong one


def test_point_temperature_warmup_blends_the_training_points_from_the_centroid_to_the_soft_argmax():
    attention = _cross_attention(None, point_temperature=0.01)
    side = attention.map_shape[0]
    with torch.no_grad():
        attention.query_weight.zero_()
        attention.query_bias.zero_()
        attention.query_bias[:, 0] = 1.0
    tokens = torch.full((1, side * side, 16), 0.0)
    tokens[0, 0, 0], tokens[0, -1, 0] = 30.0, 28.0  # the two-peak map of the test above
    position = torch.tensor([[0.0, 0.0, 0.5]])
    maps = attention.attention_maps(tokens, position)[1]
    centroid, sharp = expected_coordinates(maps), attention.soft_argmax(maps)[0]
    attention.train()
    points = {}
    for weight in (0.0, 0.25, 1.0):
        attention.sharp_point_weight = weight
        points[weight] = attention.attention_maps(tokens, position)[0]
    assert torch.allclose(points[0.0], centroid)
    assert torch.allclose(points[0.25], 0.25 * sharp + 0.75 * centroid)
    assert torch.allclose(points[1.0], sharp)
    attention.sharp_point_weight = 0.0
    attention.eval()  # evaluation always takes the soft-argmax points
    assert torch.allclose(attention.attention_maps(tokens, position)[0], sharp)
