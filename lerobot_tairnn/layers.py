"""Building blocks shared by SARNN and TAIRNN.

Each block is a small `nn.Module` that knows nothing of LeRobot; the models in `predictive_rnn.py` read as a
composition of them. Coordinates of attention points are always (x, y) = (column, row), normalised to
[0, 1] over the feature map, as in the reference SARNN.
"""

import functools
import math

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from lerobot_tairnn.fused_conv import run_conv_leaky_relu_layers

# The reference SARNN uses LeakyReLU(0.3) after every layer. Training on the CPU fuses it into the
# convolution (fused_conv.py); elsewhere it runs in place: nothing else reads a convolution's output and its
# backward needs only the result (slope > 0).
NEGATIVE_SLOPE = 0.3


def in_float32(fn):
    """Run `fn` in fp32, with its floating-point tensor arguments cast up, even inside an autocast region
    (LeRobot's `--policy.use_amp`).

    Autocast runs the convolutions in bfloat16, which is where the time goes and what they tolerate. The
    softmaxes, the attention logits and the LSTM's cell state need more than its 8 mantissa bits: a bfloat16
    number is off by up to 0.4 %, which the reference's 1e-4 softmax temperature turns into tens of logit units,
    and rounding errors would pile up in the cell state over a window. So those run here, on the (rounded)
    outputs of the convolutions.
    """

    def to_float(value):
        return value.float() if isinstance(value, Tensor) and value.is_floating_point() else value

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        tensors = [a for a in (*args, *kwargs.values()) if isinstance(a, Tensor)]
        device_type = tensors[0].device.type if tensors else "cpu"
        # Outside autocast with fp32 inputs there is nothing to do; skipping the casts and the context saves
        # a tenth of a millisecond per control step on a slow CPU (select_action calls this three times).
        if not torch.is_autocast_enabled(device_type) and all(
            t.dtype == torch.float32 or not t.is_floating_point() for t in tensors
        ):
            return fn(*args, **kwargs)
        args = [to_float(a) for a in args]
        kwargs = {k: to_float(v) for k, v in kwargs.items()}
        with torch.autocast(device_type=device_type, enabled=False):
            return fn(*args, **kwargs)

    return wrapper


def conv_geometry(stride: int) -> tuple[int, int]:
    """(kernel, padding) of an encoder layer: stride 1 is the reference 3x3 without padding (trims 2 pixels);
    stride 2 is a 4x4 with padding 1 (halves the map exactly)."""
    if stride == 1:
        return 3, 0
    if stride == 2:
        return 4, 1
    raise ValueError(f"encoder strides must be 1 or 2, got {stride}")


def encoder_output_size(size: int, strides: tuple[int, ...]) -> int:
    """Side of the feature map a `ConvEncoder` gives for an input of side `size`."""
    for stride in strides:
        kernel, padding = conv_geometry(stride)
        size = (size + 2 * padding - kernel) // stride + 1
    return size


def decoder_output_size(size: int, strides: tuple[int, ...]) -> int:
    """Side of the image an `ImageDecoder` mirroring `strides` reconstructs from a map of side `size`."""
    for stride in reversed(strides):
        kernel, padding = conv_geometry(stride)
        size = (size - 1) * stride - 2 * padding + kernel
    return size


def xavier_init(module: nn.Module) -> None:
    """The reference initialisation: xavier-uniform weights, orthogonal LSTM recurrences, zero biases."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d, nn.Linear)):
            nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.LSTMCell):
            nn.init.xavier_uniform_(m.weight_ih)
            nn.init.orthogonal_(m.weight_hh)
            nn.init.zeros_(m.bias_ih)
            nn.init.zeros_(m.bias_hh)


class ConvEncoder(nn.Module):
    """Image (B, 3, H, W) -> feature map (B, out_channels, Hm, Wm) by Conv-LeakyReLU layers.

    Used as the SARNN key-point encoder, the image encoder of both models, and the TAIRNN token encoder.
    """

    def __init__(
        self,
        hidden_channels: tuple[int, ...],
        out_channels: int,
        strides: tuple[int, ...],
        padding_mode: str = "zeros",
    ):
        super().__init__()
        if len(strides) != len(hidden_channels) + 1:
            raise ValueError(
                f"encoder_strides needs one entry per layer ({len(hidden_channels) + 1}), got {strides}"
            )
        layers: list[nn.Module] = []
        channels = (3, *hidden_channels, out_channels)
        for c_in, c_out, stride in zip(channels[:-1], channels[1:], strides, strict=True):
            kernel, padding = conv_geometry(stride)
            conv = nn.Conv2d(c_in, c_out, kernel, stride, padding, padding_mode=padding_mode)
            layers += [conv, nn.LeakyReLU(NEGATIVE_SLOPE, inplace=True)]
        self.net = nn.Sequential(*layers)

    def forward(self, image: Tensor) -> Tensor:
        # oneDNN's CPU convolutions train 1.0-1.15x (the quick preset's 14x14 maps) to 1.4-1.7x (the reference
        # 58x58 maps) faster on channels-last activations; a conv's output keeps its input's memory format, so
        # converting the input is enough (the weights stay contiguous, as safetensors checkpoints need).
        return run_conv_leaky_relu_layers(self.net, image.contiguous(memory_format=torch.channels_last))


def coordinate_grid(height: int, width: int, device=None, dtype=None) -> tuple[Tensor, Tensor]:
    """Column and row coordinates of a (height, width) map on [0, 1], each flattened to (height*width,)."""
    ys = torch.linspace(0.0, 1.0, height, device=device, dtype=dtype)
    xs = torch.linspace(0.0, 1.0, width, device=device, dtype=dtype)
    grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
    return grid_x.reshape(-1), grid_y.reshape(-1)


@functools.lru_cache(maxsize=32)
def _shared_coordinate_grid(height: int, width: int, device, dtype) -> tuple[Tensor, Tensor]:
    # Built once per map shape: five small operators a call are a tenth of an inference step. Made outside
    # inference mode, so a grid first built during an evaluation can still be saved for a later backward.
    with torch.inference_mode(False):
        return coordinate_grid(height, width, device, dtype)


def expected_coordinates(maps: Tensor) -> Tensor:
    """Spatial soft-argmax of probability maps (B, k, H, W) that sum to 1: the centroids (B, k, 2) as (x, y)."""
    height, width = maps.shape[-2:]
    grid_x, grid_y = _shared_coordinate_grid(height, width, maps.device, maps.dtype)
    flat = maps.flatten(-2)
    return torch.stack((flat @ grid_x, flat @ grid_y), dim=-1)


class SpatialSoftArgmax(nn.Module):
    """Logit maps (B, k, H, W) -> (points (B, k, 2), maps (B, k, H, W)).

    maps = softmax(logits / temperature) over the H*W locations; points = sum(maps * grid). A small
    temperature makes it close to a hard argmax (the reference uses 1e-4).
    """

    def __init__(self, temperature: float):
        super().__init__()
        self.temperature = temperature

    @in_float32
    def forward(self, logits: Tensor) -> tuple[Tensor, Tensor]:
        maps = torch.softmax(logits.flatten(-2) / self.temperature, dim=-1).view_as(logits)
        return expected_coordinates(maps), maps


class HeatmapGenerator(nn.Module):
    """Points (B, k, 2) -> Gaussian-like heatmaps (B, k, H, W): exp(-||grid - p||^2 / heatmap_size), peak 1.

    The reference's inverse spatial softmax; heatmap_size 0.1 is a sigma of about 0.22 of the map side.
    """

    def __init__(self, height: int, width: int, heatmap_size: float):
        super().__init__()
        grid_x, grid_y = coordinate_grid(height, width)
        self.register_buffer("grid_x", grid_x, persistent=False)
        self.register_buffer("grid_y", grid_y, persistent=False)
        self.shape = (height, width)
        self.heatmap_size = heatmap_size

    def forward(self, points: Tensor) -> Tensor:
        dx = self.grid_x - points[..., 0:1]
        dy = self.grid_y - points[..., 1:2]
        heatmaps = torch.exp(-(dx * dx + dy * dy) / self.heatmap_size)
        return heatmaps.view(*points.shape[:-1], *self.shape)


class ImageDecoder(nn.Module):
    """Heatmap-weighted feature maps (B, k, Hm, Wm) -> next image (B, 3, H, W) by transposed convolutions
    that mirror the encoder (LeakyReLU after every layer, the output included, as in the reference)."""

    def __init__(self, in_channels: int, hidden_channels: tuple[int, ...], strides: tuple[int, ...]):
        super().__init__()
        channels = (in_channels, *reversed(hidden_channels), 3)
        layers: list[nn.Module] = []
        for c_in, c_out, stride in zip(channels[:-1], channels[1:], reversed(strides), strict=True):
            kernel, padding = conv_geometry(stride)
            layers += [
                nn.ConvTranspose2d(c_in, c_out, kernel, stride, padding),
                nn.LeakyReLU(NEGATIVE_SLOPE, inplace=True),
            ]
        self.net = nn.Sequential(*layers)

    def forward(self, weighted_features: Tensor) -> Tensor:
        return run_conv_leaky_relu_layers(
            self.net, weighted_features.contiguous(memory_format=torch.channels_last)
        )


def quaternion_to_rotation_matrix(quaternion_wxyz: Tensor) -> Tensor:
    """Unit quaternion (..., 4) as (w, x, y, z) -> rotation matrix (..., 3, 3)."""
    w, x, y, z = quaternion_wxyz.unbind(-1)
    return torch.stack(
        (
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ),
        dim=-1,
    ).view(*quaternion_wxyz.shape[:-1], 3, 3)  # fmt: skip


class CameraFrameTransform(nn.Module):
    """The paper's coordinate transformation (CT): a point in the robot base frame -> the camera frame.

    The camera pose is given in the base frame as [x, y, z, qw, qx, qy, qz] (camera axes in the OpenCV
    convention: x right, y down, z along the optical axis), so p_camera = R^T (p_base - t).
    """

    def __init__(self, camera_pose: list[float]):
        super().__init__()
        pose = torch.as_tensor(camera_pose, dtype=torch.float32)
        rotation = quaternion_to_rotation_matrix(pose[3:] / pose[3:].norm())
        self.register_buffer("camera_from_base_rotation", rotation.T.contiguous())
        self.register_buffer("camera_position", pose[:3].clone())

    def forward(self, points_base: Tensor) -> Tensor:
        return (points_base - self.camera_position) @ self.camera_from_base_rotation.T


KEY_NORM_AXES = ("token", "image")  # what TAIRNN's key LayerNorm may normalise over
# What TAIRNN's queries read: the end-effector position (the paper), or, as an ablation of that, the centre of
# the data's positions whatever the tool does (the queries are then their bias alone).
QUERY_POSITIONS = ("end_effector", "constant")


class ImageLayerNorm(nn.Module):
    """Layer normalisation of a set of tokens (B, N, C) over all N*C values of each image, with a per-feature
    gain and bias: GroupNorm with one group, on tokens."""

    def __init__(self, num_features: int):
        super().__init__()
        self.norm = nn.GroupNorm(1, num_features)

    def forward(self, tokens: Tensor) -> Tensor:
        return self.norm(tokens.transpose(1, 2)).transpose(1, 2)


class StateQueriedCrossAttention(nn.Module):
    """TAIRNN's attention generation (Sec. II-B, eqs. 1-3).

    K = LayerNorm(TokenEncoder(I_t) + positional encoding) over the N = Hp*Wp tokens (the LayerNorm is
    optional: `key_layer_norm`), Q = k independent linear maps of the end-effector position in the camera
    frame, A = softmax(Q K^T / sqrt(C)) used directly as k spatial maps. The k attention points are the
    maps' centroids, or, with a `point_temperature`, what the Spatial Soft-Argmax layer SARNN uses (softmax
    of the map over a temperature, then the centroid) makes of them. While `sharp_point_weight` (set by the
    policy during training) is below 1, training points are that blend of the soft-argmax points and the
    centroids; evaluation always uses the soft-argmax points.
    """

    uses_position = True

    def __init__(
        self,
        token_encoder: ConvEncoder,
        token_dim: int,
        map_shape: tuple[int, int],
        num_points: int,
        camera_transform: CameraFrameTransform,
        position_center_camera: Tensor,
        position_scale_m: float,
        query_init_logit_std: float,
        query_position_init_logit_std: float | None,
        key_layer_norm: bool,
        key_norm_axes: str,
        point_temperature: float | None = None,
        query_position: str = "end_effector",
    ):
        super().__init__()
        if query_position not in QUERY_POSITIONS:
            raise ValueError(f"query_position must be one of {QUERY_POSITIONS}, got {query_position!r}")
        self.constant_query = query_position == "constant"
        self.token_encoder = token_encoder
        self.positional_encoding = nn.Parameter(torch.zeros(map_shape[0] * map_shape[1], token_dim))
        nn.init.normal_(self.positional_encoding, std=0.02)
        # The paper's keys are layer-normalised; per token (the transformer convention) that removes each
        # token's feature magnitude, which is how SARNN's maps find salient spots. Over the whole image (Ba et
        # al.'s layer) the keys get unit scale but keep which tokens respond more; without a norm (TAIRNN's default)
        # every key keeps its magnitude.
        if not key_layer_norm:
            self.key_norm = nn.Identity()
        elif key_norm_axes == "token":
            self.key_norm = nn.LayerNorm(token_dim)
        elif key_norm_axes == "image":
            self.key_norm = ImageLayerNorm(token_dim)
        else:
            raise ValueError(f"key_norm_axes must be one of {KEY_NORM_AXES}, got {key_norm_axes!r}")
        self.camera_transform = camera_transform
        # Camera-frame positions are centred and scaled so the query layers see inputs of order 1.
        self.register_buffer("position_center_camera", position_center_camera.clone())
        self.position_scale_m = position_scale_m
        # k independent Linear(3 -> C) layers, held as one batched weight.
        # On layer-normalised keys (unit-variance components) query components of std g give logits
        # Q K^T / sqrt(C) of std about g. The bias (the part of each query that looks for the same content
        # wherever the tool is) starts at the requested spread: a large one starts the k maps peaked, and on
        # per-token-normalised keys such peaks sit on arbitrary spots and stay there, so the paper preset
        # starts soft.
        # The position-dependent weights start at the usual Xavier scale unless a spread is asked for (the
        # logit std for a unit offset).
        self.query_weight = nn.Parameter(torch.empty(num_points, token_dim, 3))
        if query_position_init_logit_std is None:
            nn.init.xavier_uniform_(self.query_weight)
        else:
            nn.init.normal_(self.query_weight, std=query_position_init_logit_std)
        self.query_bias = nn.Parameter(torch.randn(num_points, token_dim) * query_init_logit_std)
        self.map_shape = tuple(map_shape)
        self.scale = 1.0 / math.sqrt(token_dim)
        # A map with several peaks, or mass spread over the whole image, has its centroid between them, pulled
        # towards the image centre; the soft-argmax's softmax moves the point to the map's strongest peak.
        self.soft_argmax = None if point_temperature is None else SpatialSoftArgmax(point_temperature)
        # A saturated soft-argmax passes almost no gradient to the tokens away from its peak, so a map that
        # starts peaked on an arbitrary token can stay there; the centroid's share lets every token learn.
        self.sharp_point_weight = 1.0

    def keys(self, image: Tensor) -> Tensor:
        tokens = self.token_encoder(image).flatten(2).transpose(1, 2)  # (B, N, C)
        return self.key_norm(tokens + self.positional_encoding)

    def queries(self, position_base: Tensor) -> Tensor:
        position = (
            self.camera_transform(position_base) - self.position_center_camera
        ) / self.position_scale_m
        if self.constant_query:
            position = torch.zeros_like(position)
        # One matmul over the k*C query components: the einsum it replaces gave the same numbers, at twice
        # the dispatch cost of a batch-1 inference step.
        batch, (k, channels) = position.shape[0], self.query_bias.shape
        weight = self.query_weight.reshape(k * channels, 3)
        return nn.functional.linear(position, weight, self.query_bias.reshape(-1)).view(batch, k, channels)

    def logit_spread(self, image: Tensor, position_base: Tensor) -> tuple[Tensor, Tensor]:
        """How much each map depends on where the tool is: the SD over the tokens of the logits' part that
        comes from the end-effector position and of the part that comes from the query bias, (k,) each,
        averaged over the frames. A position part far below the bias part means the queries are blind to it."""
        keys = self.keys(image).transpose(1, 2)
        bias_part = self.query_bias @ keys * self.scale
        position_part = (self.queries(position_base) - self.query_bias) @ keys * self.scale
        return position_part.std(-1).mean(0), bias_part.std(-1).mean(0)

    def forward(self, image: Tensor, position_base: Tensor) -> tuple[Tensor, Tensor]:
        return self.attention_maps(self.keys(image), position_base)

    @in_float32
    def attention_maps(self, keys: Tensor, position_base: Tensor) -> tuple[Tensor, Tensor]:
        scores = self.queries(position_base) @ keys.transpose(1, 2) * self.scale
        maps = torch.softmax(scores, dim=-1).unflatten(-1, self.map_shape)
        if self.soft_argmax is None:
            return expected_coordinates(maps), maps
        sharp = self.soft_argmax(maps)[0]
        weight = self.sharp_point_weight if self.training else 1.0
        if weight >= 1.0:
            return sharp, maps
        return weight * sharp + (1.0 - weight) * expected_coordinates(maps), maps


class SpatialSoftmaxAttention(nn.Module):
    """SARNN's attention generation: k key-point maps from the image alone, then a spatial soft-argmax."""

    uses_position = False  # the model skips computing the end-effector position for it

    def __init__(self, keypoint_encoder: ConvEncoder, temperature: float):
        super().__init__()
        self.keypoint_encoder = keypoint_encoder
        self.soft_argmax = SpatialSoftArgmax(temperature)

    def forward(self, image: Tensor, position_base: Tensor | None = None) -> tuple[Tensor, Tensor]:
        return self.soft_argmax(self.keypoint_encoder(image))


def masked_mse(prediction: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """Mean squared error over the entries whose leading dims are selected by the boolean `mask`."""
    if not mask.any():
        return prediction.sum() * 0.0
    return F.mse_loss(prediction[mask], target[mask])
