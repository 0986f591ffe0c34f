"""What SARNN and TAIRNN share: the config fields, the deep-predictive model and the LeRobot policy adapter.

The two models differ only in the attention generator they hand to `PredictiveRNN` (the paper's Fig. 1b):
SARNN's `SpatialSoftmaxAttention` sees the image alone, TAIRNN's `StateQueriedCrossAttention` queries the
image with the robot's own end-effector position.

Training sequences. LeRobot's sampler draws single frames; the delta indices ask, for a frame i, for the
`sequence_length` frames ending at i plus frame i + 1 (the prediction target). Indices before the episode
start come back padded, and the recurrent state is held at zero through them, so every window runs the
LSTM from the episode start with a zero state, exactly as `select_action` does at evaluation. Windows of
frames later than `sequence_length` start mid-episode from a zero state; the default covers the approach
phase the paper evaluates.
"""

import copy
import logging
from dataclasses import dataclass, field
from typing import Any

import torch
from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim.optimizers import AdamConfig
from lerobot.optim.schedulers import CosineAnnealingWithWarmupSchedulerConfig
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import Tensor, nn

from lerobot_tairnn.augment import AugmentationConfig, augment_images
from lerobot_tairnn.cpu_memory import keep_freed_memory
from lerobot_tairnn.layers import (
    ConvEncoder,
    HeatmapGenerator,
    ImageDecoder,
    decoder_output_size,
    encoder_output_size,
    expected_coordinates,
    in_float32,
    masked_mse,
    xavier_init,
)


@dataclass
class PredictiveRNNConfig(PreTrainedConfig):
    """Fields shared by SARNN and TAIRNN (the defaults are the fast CPU recipe; see configs/ for presets).

    Args:
        n_obs_steps: observations per policy call; 1, the recurrence carries the history.
        normalization_mapping: images stay in [0, 1]; state and action are min-max scaled to [-1, 1].
        sequence_length: frames per training window (truncated back-propagation through time); windows end
            at the sampled frame and reach back to the episode start when it is nearer.
        num_attention_points: k, the number of attention points (the paper fixes k = 6).
        encoder_channels: channels of the hidden conv layers of every encoder (reference: 16, 32).
        encoder_strides: stride of each encoder layer, 1 (3x3, no padding, the reference) or 2 (4x4,
            halves the map). (1, 1, 1) is the reference 58x58 map at 64x64; (2, 2, 1) gives 14x14 and is
            about 15x cheaper. The image decoder mirrors them.
        encoder_padding_mode: how the stride-2 encoder layers pad the frame ("zeros", "replicate" or
            "reflect"; stride-1 layers do not pad). Zero padding gives the border of every feature map a
            signature of its own whatever the image shows; "replicate" makes border features look like their
            neighbours'.
        hidden_dim: LSTM state size (the reference rec_dim is 50).
        heatmap_size: width of the heatmaps made from predicted points, exp(-d^2 / heatmap_size).
        encoder_chunk_frames: in training the encoders and decoder run over all frames of a batch at once;
            a positive value runs them over chunks of this many frames instead, which keeps activations in
            cache on CPUs (see benchmarks/bench_training.py). 0 means one call.
        image_loss_weight: lambda_img, weight of the next-image MSE.
        image_loss_frame_fraction: share of a training batch's frames whose next image is rebuilt for the
            image loss, a fresh random subset each step (1.0: all of them). The image branch (image encoder,
            heatmaps, decoder) is most of a training step's convolutions, and only the image loss reads it; the
            MSE over a random subset is an unbiased estimate of the MSE over all frames, so a fraction below 1
            trades a noisier image gradient for a faster step. The action path always sees every frame, and
            outside training (an eval loss) every frame is rebuilt.
        state_loss_weight: lambda_state, weight of the next-state (action) MSE.
        future_pose_horizon: also train a head to predict, at every step t, the pose the demonstration reached
            at t + this many steps (the action at t + horizon - 1), an auxiliary target that only training
            reads; 0 turns it off, and 1 would repeat the next-state target. The next pose is mostly the
            current pose and velocity, so the next-state loss barely asks the attention where the tool is
            going; a pose some 30 steps ahead (a demonstration's approach takes 28-37) is where the target
            is, from the first frame on. The extra actions come from the action delta indices, so no image
            is loaded for them, and a target past the episode's end is LeRobot padding, left out of the loss.
            `select_action` never runs the head.
        future_pose_loss_weight: weight of that head's MSE (in the action's normalised units, as the
            next-state loss).
        attention_loss_weight: lambda_attn, weight of the attention-point loss (squared Euclidean distance
            between the predicted points for t+1 and the points the generator extracts at t+1).
        attention_loss_warmup_steps: the attention weight ramps from 0 along an S-curve over these
            optimiser steps, as in the reference.
        detach_attention_targets: stop the attention-point loss from moving the generator's own points
            (they become fixed targets for the point head). The reference does not detach; detaching removes
            the pull of that loss towards points that never move.
        attention_spread_weight: weight of a penalty on attention points that barely move over the frames of
            a training batch (0 turns it off). A point locked on a fixed spot (an image border, say) sits
            there whatever the frame shows and tells the LSTM nothing; the penalty is
            mean over the k points of max(0, attention_spread_floor - SD), the SD of each point's position
            over every real frame of the batch (x and y together). Its gradient flows through the SD of the
            centroids of the generator's maps, which are the points themselves except for TAIRNN with a
            point_temperature, whose saturated soft-argmax passes almost no gradient back to the tokens
            away from a map's peak: there the penalty shifts a still point's map mass with the frame, so that
            its peak can follow.
        attention_spread_floor: the SD (on the [0, 1] image coordinates) below which a point is penalised.
            On training batches (augmented) of the 15 demonstrations, TAIRNN's locked points
            (point_temperature 0.01, two seeds) spread 0.004-0.033, and every point of its two seeds that
            ended 14-17 mm from the target 0.088-0.29. The map centroids do not tell the two apart
            (0.05-0.07 locked, 0.04-0.26 not), hence the measurement on the points.
        augmentation: input augmentation during training (see AugmentationConfig).
        input_mixing_ratio: closed-loop input x = r * measured + (1 - r) * previously predicted state
            (1.0: sensors only; the reference often uses 0.8).
        residual_action: predict the next pose as the measured pose plus a learned step (the action head,
            started at zero, gives the step in the action's normalised units) instead of the absolute pose
            straight from the LSTM. The output is the same absolute next pose; what changes is what the
            network has to produce: a motion rather than a place. The measured pose is the sensor's, before
            state noise and input mixing, in training and at evaluation alike. Off by default: it ended 15-26
            mm further from the target on two TAIRNN seeds (docs/results.md).
        lstm_tool_image_point: also feed the LSTM the tool tip's position projected into the image plane
            (x / z and y / z of the end-effector position in the camera frame, from the same state the LSTM
            reads). The attention points locate things in the image and the state locates the tool in the
            robot's frame; relating the two takes the camera projection, which the LSTM would otherwise learn
            from the demonstrations. Needs the camera pose, so TAIRNN only. Off by default: on three TAIRNN
            training seeds it ended -2.8, +10.4 and +21.4 mm from the default's distance, and on all three its
            points followed the sphere less (docs/results.md).
        ema_decay: keep an exponential moving average of the weights, updated after every optimiser step with
            this decay (0 turns it off; 0.99 averages over about the last 100 steps). The average is what acts:
            `select_action`, and `forward` in eval mode (lerobot-train's eval loss); training updates the raw
            weights as usual. A checkpoint holds both, so `--resume=true` picks the average up where it
            stopped. The decay warms up as min(ema_decay, (1 + t) / (10 + t)), t the updates so far, so the
            first steps do not drag in the random initialisation; over the quick preset's 1,500 steps that
            warm-up, not a decay of 0.995 or more, sets the horizon (about the last 170 steps at the end).
        optimizer_lr: Adam learning rate.
        optimizer_eps: Adam epsilon (the reference uses 1e-7).
        optimizer_weight_decay: Adam weight decay.
        optimizer_grad_clip_norm: gradient norm clip applied by lerobot-train (0 disables).
        scheduler_warmup_steps: None keeps a constant learning rate; an int selects linear warm-up over that
            many steps followed by cosine annealing to zero at the end of training.
        keep_freed_cpu_memory: on a CPU, have glibc's malloc keep the memory a training step frees for the
            next step instead of returning it to the OS, which makes the next step page-fault its activations
            in again (`lerobot_tairnn.cpu_memory`; model steps 1.03-1.36x and lerobot-train steps 1.09x
            faster here). Process-wide; the process keeps its peak memory. No effect off Linux/glibc or on
            other devices.
        use_amp (LeRobot's own field): train and evaluate in autocast. On a CPU that is bfloat16, which the
            convolutions take (the time goes there) while the soft-argmax, attention logits, LSTM and heads
            stay in fp32 (`layers.in_float32`). The quick preset sets it; on a CPU without bfloat16
            instructions (AVX512-BF16 or AMX) the config switches it off with a warning, as LeRobot does on
            devices without AMP, so checkpoints loaded there evaluate in fp32 too.
    """

    n_obs_steps: int = 1
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MIN_MAX,
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )

    # Input / output structure.
    sequence_length: int = 48

    # Architecture.
    num_attention_points: int = 6
    encoder_channels: tuple[int, ...] = (16, 32)
    encoder_strides: tuple[int, ...] = (2, 2, 1)
    encoder_padding_mode: str = "zeros"
    hidden_dim: int = 64
    heatmap_size: float = 0.05
    encoder_chunk_frames: int = 0

    # Loss.
    image_loss_weight: float = 0.1
    image_loss_frame_fraction: float = 1.0
    state_loss_weight: float = 1.0
    future_pose_horizon: int = 0
    future_pose_loss_weight: float = 1.0
    attention_loss_weight: float = 0.1
    attention_loss_warmup_steps: int = 1000
    detach_attention_targets: bool = False
    attention_spread_weight: float = 0.0
    attention_spread_floor: float = 0.05

    # Augmentation and closed loop.
    augmentation: AugmentationConfig = field(default_factory=AugmentationConfig)
    input_mixing_ratio: float = 1.0
    residual_action: bool = False
    lstm_tool_image_point: bool = False
    ema_decay: float = 0.0

    # Training preset.
    optimizer_lr: float = 1e-3
    optimizer_eps: float = 1e-7
    optimizer_weight_decay: float = 0.0
    optimizer_grad_clip_norm: float = 10.0
    scheduler_warmup_steps: int | None = None
    keep_freed_cpu_memory: bool = True

    def __post_init__(self):
        super().__post_init__()
        if self.sequence_length < 2:
            raise ValueError(f"sequence_length must be at least 2, got {self.sequence_length}")
        if self.num_attention_points < 1:
            raise ValueError(f"num_attention_points must be positive, got {self.num_attention_points}")
        if self.future_pose_horizon < 0 or self.future_pose_horizon == 1 or self.future_pose_loss_weight < 0:
            raise ValueError(
                "future_pose_horizon must be 0 (off) or at least 2 steps (1 is the next-state target itself) and "
                f"future_pose_loss_weight 0 or more, got {self.future_pose_horizon} and "
                f"{self.future_pose_loss_weight}"
            )
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in [0, 1) (0 turns the average off), got {self.ema_decay}")
        if not 0.0 < self.image_loss_frame_fraction <= 1.0:
            raise ValueError(
                "image_loss_frame_fraction must be in (0, 1] (1 rebuilds every frame), got "
                f"{self.image_loss_frame_fraction}"
            )
        if self.attention_spread_weight < 0 or self.attention_spread_floor <= 0:
            raise ValueError(
                "attention_spread_weight must be 0 or more (0 turns the penalty off) and attention_spread_floor "
                f"positive, got {self.attention_spread_weight} and {self.attention_spread_floor}"
            )
        if not 0.0 <= self.input_mixing_ratio <= 1.0:
            raise ValueError(f"input_mixing_ratio must be in [0, 1], got {self.input_mixing_ratio}")
        if self.encoder_padding_mode not in ("zeros", "replicate", "reflect"):
            raise ValueError(
                f"encoder_padding_mode must be 'zeros', 'replicate' or 'reflect', got {self.encoder_padding_mode!r}"
            )
        self.encoder_channels = tuple(self.encoder_channels)
        self.encoder_strides = tuple(self.encoder_strides)
        if self.use_amp and not amp_runs_natively(self.device):
            # LeRobot's own config switches AMP off where it is unavailable; emulated bfloat16 is available but
            # 3.3-4.8x slower than fp32 (benchmarks/bench_training.py), which would turn the quick preset's
            # minutes into hours.
            logging.warning(
                "--policy.use_amp=true on a CPU without bfloat16 instructions (AVX512-BF16 or AMX), where "
                "bfloat16 is emulated and trains 3-5x slower than fp32: deactivating AMP, so this run "
                "trains (or evaluates) in fp32. Pass --policy.use_amp=false to silence this."
            )
            self.use_amp = False

    @property
    def observation_delta_indices(self) -> list[int]:
        return list(range(1 - self.sequence_length, 2))

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(1 - self.sequence_length, max(1, self.future_pose_horizon)))

    @property
    def reward_delta_indices(self) -> None:
        return None

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(
            lr=self.optimizer_lr,
            eps=self.optimizer_eps,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> CosineAnnealingWithWarmupSchedulerConfig | None:
        if self.scheduler_warmup_steps is None:
            return None
        return CosineAnnealingWithWarmupSchedulerConfig(num_warmup_steps=self.scheduler_warmup_steps)

    @property
    def image_key(self) -> str:
        return next(iter(self.image_features))

    @property
    def feature_map_shape(self) -> tuple[int, int]:
        _, height, width = self.image_features[self.image_key].shape
        return encoder_output_size(height, self.encoder_strides), encoder_output_size(
            width, self.encoder_strides
        )

    def validate_features(self) -> None:
        """Check the dataset's features fit the model; called when the policy is built."""
        name = self.type.upper()
        if len(self.image_features) != 1:
            raise ValueError(
                f"{name} needs exactly one camera image feature (e.g. 'observation.image'), got "
                f"{list(self.image_features)}. Record demonstrations with lerobot-tairnn-record, or select one "
                "camera with --rename_map."
            )
        channels, height, width = self.image_features[self.image_key].shape
        if channels != 3:
            raise ValueError(
                f"'{self.image_key}' must be an RGB image (3 channels), got shape {(channels, height, width)}."
            )
        for side, size in (("height", height), ("width", width)):
            mapped = encoder_output_size(size, self.encoder_strides)
            if mapped < 2 or decoder_output_size(mapped, self.encoder_strides) != size:
                raise ValueError(
                    f"'{self.image_key}' {side} {size} does not fit --policy.encoder_strides="
                    f"{list(self.encoder_strides)}: the decoder would not rebuild a {size}-pixel image. "
                    "Record at 64x64 (the paper's size), or use a size divisible by 4 with strides (2, 2, 1)."
                )
        if self.robot_state_feature is None:
            raise ValueError(
                f"{name} needs the robot state feature '{OBS_STATE}' (tool-tip position + quaternion); "
                "the dataset has none. Record with lerobot-tairnn-record, or rename your state feature."
            )
        if self.action_feature is None:
            raise ValueError(f"{name} needs an '{ACTION}' output feature (the next tool pose).")
        state_dim = self.robot_state_feature.shape[0]
        action_dim = self.action_feature.shape[0]
        if self.residual_action and state_dim != action_dim:
            raise ValueError(
                f"residual_action adds the predicted step to the measured state, so '{ACTION}' ({action_dim}) "
                f"and '{OBS_STATE}' ({state_dim}) must have the same width; set --policy.residual_action=false."
            )
        if self.input_mixing_ratio < 1.0 and state_dim != action_dim:
            raise ValueError(
                f"input_mixing_ratio < 1 mixes predicted actions into the state, so '{ACTION}' ({action_dim}) "
                f"and '{OBS_STATE}' ({state_dim}) must have the same width; set --policy.input_mixing_ratio=1."
            )


def cpu_has_native_bf16() -> bool:
    """Whether this CPU computes bfloat16 in hardware (AVX512-BF16 or AMX), where autocast pays off."""
    checks = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")
    return any(getattr(torch.cpu, name, lambda: False)() for name in checks)


def amp_runs_natively(device: str | None) -> bool:
    """Whether autocast on `device` computes in hardware: everywhere but a CPU without bfloat16 instructions,
    where PredictiveRNNConfig switches `use_amp` off."""
    return device != "cpu" or cpu_has_native_bf16()


def chunked(fn, chunk: int, *tensors: Tensor):
    """fn(*tensors) computed over slices of `chunk` rows (all at once when chunk <= 0), concatenated; a tuple
    of outputs comes back as a tuple, each one concatenated."""
    if chunk <= 0 or len(tensors[0]) <= chunk:
        return fn(*tensors)
    parts = [fn(*(t[i : i + chunk] for t in tensors)) for i in range(0, len(tensors[0]), chunk)]
    if isinstance(parts[0], tuple):
        return tuple(torch.cat(outputs) for outputs in zip(*parts, strict=True))
    return torch.cat(parts)


class MinMaxScaler(nn.Module):
    """LeRobot's MIN_MAX normalisation of one feature, kept inside the model so it can reason in metres
    (TAIRNN's camera transform) and mix predicted actions into the state. Saved with the weights."""

    def __init__(self, dim: int, stats: dict | None):
        super().__init__()
        low = torch.zeros(dim) if stats is None else torch.as_tensor(stats["min"], dtype=torch.float32)
        high = torch.ones(dim) if stats is None else torch.as_tensor(stats["max"], dtype=torch.float32)
        self.register_buffer("low", low.reshape(dim).clone())
        self.register_buffer("high", high.reshape(dim).clone())

    def _span(self) -> Tensor:
        span = self.high - self.low
        return torch.where(span == 0, 1e-8, span)

    def to_raw(self, normalized: Tensor) -> Tensor:
        return (normalized + 1) / 2 * self._span() + self.low

    def to_normalized(self, raw: Tensor) -> Tensor:
        return 2 * (raw - self.low) / self._span() - 1


class PredictiveRNN(nn.Module):
    """Deep-predictive-learning model: attention points and state -> LSTM -> next state, next points and
    (through heatmap-weighted image-encoder features and a transposed-conv decoder) the next image."""

    def __init__(self, config: PredictiveRNNConfig, attention: nn.Module, state_scaler: MinMaxScaler):
        super().__init__()
        k = config.num_attention_points
        state_dim = config.robot_state_feature.shape[0]
        action_dim = config.action_feature.shape[0]
        self.config = config
        self.attention = attention
        self.image_encoder = ConvEncoder(
            config.encoder_channels, k, config.encoder_strides, config.encoder_padding_mode
        )
        if config.lstm_tool_image_point and not hasattr(attention, "camera_transform"):
            raise ValueError(
                f"--policy.lstm_tool_image_point projects the tool tip into the image with the camera pose, "
                f"which {config.type.upper()} does not use; use TAIRNN or set it to false."
            )
        tool_point_dim = 2 if config.lstm_tool_image_point else 0
        self.core = nn.LSTMCell(2 * k + state_dim + tool_point_dim, config.hidden_dim)
        self.action_head = nn.Linear(config.hidden_dim, action_dim)
        self.point_head = nn.Linear(config.hidden_dim, 2 * k)
        self.future_pose_head = (
            nn.Linear(config.hidden_dim, action_dim) if config.future_pose_horizon else None
        )
        self.heatmaps = HeatmapGenerator(*config.feature_map_shape, config.heatmap_size)
        self.decoder = ImageDecoder(k, config.encoder_channels, config.encoder_strides)
        self.state_scaler = state_scaler
        for block in (self.image_encoder, self.core, self.action_head, self.point_head, self.decoder):
            xavier_init(block)
        if self.future_pose_head is not None:
            xavier_init(self.future_pose_head)
        if config.residual_action:
            # A zero step first: the policy starts by holding the measured pose, not at a random offset from it.
            nn.init.zeros_(self.action_head.weight)
            nn.init.zeros_(self.action_head.bias)

    def end_effector_position(self, state: Tensor) -> Tensor:
        """The tool-tip position in the robot base frame (m), the first 3 values of a normalised state."""
        return self.state_scaler.to_raw(state)[..., :3]

    def tool_image_point(self, state: Tensor) -> Tensor:
        """The tool tip on the camera's normalised image plane, (x / z, y / z) in the camera frame."""
        camera = self.attention.camera_transform(self.end_effector_position(state))
        return camera[..., :2] / camera[..., 2:].clamp_min(1e-3)

    def attend(self, image: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        """Attention points (N, k, 2) and maps (N, k, Hm, Wm) for frames and their normalised states."""
        position = self.end_effector_position(state) if self.attention.uses_position else None
        return self.attention(image, position)

    @in_float32
    def step(
        self, points: Tensor, state: Tensor, hidden: tuple[Tensor, Tensor] | None
    ) -> tuple[Tensor, Tensor, tuple[Tensor, Tensor]]:
        """One recurrent step: -> (next action, next points (B, k, 2), new hidden state)."""
        action, (h, c) = self.act(points, state, hidden)
        return action, self.point_head(h).view_as(points), (h, c)

    @in_float32
    def act(
        self, points: Tensor, state: Tensor, hidden: tuple[Tensor, Tensor] | None
    ) -> tuple[Tensor, tuple[Tensor, Tensor]]:
        """`step` without the point prediction, which only the training loss reads: -> (action, hidden)."""
        inputs = [points.flatten(1), state]
        if self.config.lstm_tool_image_point:
            inputs.append(self.tool_image_point(state))
        h, c = self.core(torch.cat(inputs, dim=-1), hidden)
        return self.action_head(h), (h, c)

    @in_float32
    def future_pose(self, hidden: Tensor) -> Tensor:
        """The pose `future_pose_horizon` steps ahead, from LSTM outputs (..., hidden_dim); training only."""
        return self.future_pose_head(hidden)

    def loss(
        self,
        images: Tensor,
        states: Tensor,
        actions: Tensor,
        frame_valid: Tensor,
        action_valid: Tensor,
        attention_weight: float,
        action_base: Tensor | None = None,
    ) -> dict[str, Tensor]:
        """Losses over a window: images (B, T+1, 3, H, W), states (B, T+1, S), actions (B, T+E, A), normalised,
        the T actions of the input frames followed by E = future_pose_horizon - 1 more (none when it is off), as
        the delta indices lay them out; frame_valid (B, T+1) and action_valid (B, T+E) say which entries are
        real (not padding); action_base (B, T, A), if given, is added to the action head's outputs
        (`residual_action`)."""
        cfg = self.config
        batch, steps = images.shape[0], images.shape[1] - 1
        extra = max(0, cfg.future_pose_horizon - 1)
        if actions.shape[1] != steps + extra:
            raise ValueError(
                f"'{ACTION}' has {actions.shape[1]} steps for {steps + 1} frames; the policy's delta indices ask "
                f"for {steps + extra} (one per input frame, plus future_pose_horizon - 1 = {extra} more). "
                "Build training batches with lerobot-train, which reads them from the policy config."
            )
        # The pose future_pose_horizon steps after input frame t is the action at t + extra.
        future_poses, future_valid = actions[:, extra : extra + steps], action_valid[:, extra : extra + steps]
        actions, action_valid = actions[:, :steps], action_valid[:, :steps]
        input_valid = frame_valid[:, :steps]
        next_valid = input_valid & frame_valid[:, 1:]
        input_frames = images[:, :steps][input_valid]
        target_frames = images[:, 1:][next_valid]
        input_states = attention_states = states[:, :steps]
        next_valid_of_inputs = next_valid[input_valid]  # which encoded frames have a next frame to predict
        if cfg.augmentation.enable:
            input_frames = augment_images(input_frames, cfg.augmentation)
            input_states = input_states + torch.randn_like(input_states) * cfg.augmentation.state_noise_std
            if cfg.augmentation.state_noise_in_attention:
                attention_states = input_states

        # The encoders do not depend on the recurrence: run them once over every real frame of the batch.
        points_valid, maps_valid = chunked(
            self.attend, cfg.encoder_chunk_frames, input_frames, attention_states[input_valid]
        )
        points = points_valid.new_zeros(batch, steps, *points_valid.shape[1:])
        points[input_valid] = points_valid
        lstm_points = points
        if cfg.augmentation.enable and cfg.augmentation.point_noise_std > 0:
            lstm_points = points + torch.randn_like(points) * cfg.augmentation.point_noise_std

        hidden = None
        first = int(input_valid.float().argmax(dim=1).min())  # skip leading steps padded in every row
        predicted_actions, predicted_points, outputs = [], [], []
        for t in range(first, steps):
            action, next_points, (h, c) = self.step(lstm_points[:, t], input_states[:, t], hidden)
            # Zero the state through padding so each row's recurrence starts at its episode start.
            keep = input_valid[:, t : t + 1].to(h.dtype)
            hidden = (h * keep, c * keep)
            predicted_actions.append(action)
            predicted_points.append(next_points)
            outputs.append(h)
        predicted_actions = torch.stack(predicted_actions, dim=1)
        if action_base is not None:
            predicted_actions = predicted_actions + action_base[:, first:]
        predicted_points = torch.stack(predicted_points, dim=1)
        input_valid, next_valid = input_valid[:, first:], next_valid[:, first:]

        state_loss = masked_mse(predicted_actions, actions[:, first:], action_valid[:, first:] & input_valid)
        attention_targets = points[:, first + 1 :]
        if cfg.detach_attention_targets:
            attention_targets = attention_targets.detach()
        attention_loss = masked_mse(
            predicted_points[:, :-1], attention_targets, input_valid[:, :-1] & input_valid[:, 1:]
        )
        # Heatmaps of the predicted points weight the image features of frame t to rebuild frame t + 1.
        rebuild_points = predicted_points[next_valid]
        if self.training and cfg.image_loss_frame_fraction < 1.0 and len(target_frames) > 1:
            keep = max(1, round(cfg.image_loss_frame_fraction * len(target_frames)))
            pick = torch.randperm(len(target_frames), device=target_frames.device)[:keep]
            # Gather only the picked input frames, not a copy of every one first.
            rebuild_frames = input_frames[next_valid_of_inputs.nonzero().squeeze(1)[pick]]
            rebuild_points, target_frames = rebuild_points[pick], target_frames[pick]
        else:
            rebuild_frames = input_frames[next_valid_of_inputs]
        rebuilt = chunked(
            lambda frames, next_points: self.decoder(self.image_encoder(frames) * self.heatmaps(next_points)),
            cfg.encoder_chunk_frames,
            rebuild_frames,
            rebuild_points,
        )
        image_loss = (
            nn.functional.mse_loss(rebuilt, target_frames) if len(target_frames) else rebuilt.sum() * 0
        )
        total = (
            cfg.state_loss_weight * state_loss
            + cfg.image_loss_weight * image_loss
            + attention_weight * attention_loss
        )
        losses = {"state_loss": state_loss, "image_loss": image_loss, "attention_loss": attention_loss}
        if self.future_pose_head is not None:
            predicted_futures = self.future_pose(torch.stack(outputs, dim=1))
            losses["future_pose_loss"] = masked_mse(
                predicted_futures, future_poses[:, first:], future_valid[:, first:] & input_valid
            )
            total = total + cfg.future_pose_loss_weight * losses["future_pose_loss"]
        if cfg.attention_spread_weight > 0:
            centroids = expected_coordinates(maps_valid)
            losses["spread_loss"] = spread_shortfall(points_valid, cfg.attention_spread_floor, centroids)
            total = total + cfg.attention_spread_weight * losses["spread_loss"]
        return {"loss": total, **losses}


@in_float32
def spread_shortfall(points: Tensor, floor: float, gradient_points: Tensor | None = None) -> Tensor:
    """Mean over the k points (N, k, 2) of how far the SD of each one's position over the N frames falls
    short of `floor` (0 for a point that moves enough). With `gradient_points` (N, k, 2) the shortfall is
    still measured on `points`, but its gradient flows through the SD of `gradient_points` instead."""
    if len(points) < 2:
        return points.sum() * 0.0

    def spread(p: Tensor) -> Tensor:
        return (p.var(dim=0, unbiased=False).sum(-1) + 1e-6).sqrt()

    measured = spread(points)
    if gradient_points is not None:
        pushed = spread(gradient_points)
        measured = measured.detach() + pushed - pushed.detach()
    return torch.relu(floor - measured).mean()


def s_curve(step: int, warmup_steps: int) -> float:
    """Smooth ramp from 0 to 1 over `warmup_steps` (the reference's sigmoid-shaped attention-loss schedule)."""
    if warmup_steps <= 0:
        return 1.0
    x = min(step / warmup_steps, 1.0)
    return x * x * (3 - 2 * x)


def check_finite(batch: dict[str, Tensor], keys: tuple[str, ...]) -> None:
    for key in keys:
        value = batch.get(key)
        # A sum is NaN or inf whenever an entry is, at a third of the cost of an element-wise test on a
        # training batch of images; the exact test only runs to confirm.
        if isinstance(value, Tensor) and not torch.isfinite(value.sum()) and not torch.isfinite(value).all():
            raise ValueError(
                f"'{key}' contains NaN or inf. Check the dataset (or the sensor/env feeding the policy); "
                "LeRobot's normalisation cannot repair non-finite values."
            )


class PredictiveRNNPolicy(PreTrainedPolicy):
    """LeRobot adapter shared by SARNN and TAIRNN: batch in, loss or action out, recurrent state per env.

    Subclasses name their config and build their attention generator in `make_attention`.

    Inspecting attention: after each `select_action`, `policy.last_attention` holds
    {"points": (B, k, 2) in [0, 1] as (x = column, y = row) of the image, "maps": (B, k, Hm, Wm)}, the
    attention points and the k maps they are the centroids of (each map sums to 1).
    """

    config_class = PredictiveRNNConfig
    name = "predictive_rnn"

    def __init__(
        self, config: PredictiveRNNConfig, dataset_stats: dict | None = None, dataset_meta=None, **kwargs
    ):
        super().__init__(config)
        config.validate_features()
        if config.keep_freed_cpu_memory and config.device == "cpu":
            keep_freed_memory()
        stats = dataset_stats or {}
        state_dim = config.robot_state_feature.shape[0]
        action_dim = config.action_feature.shape[0]
        state_scaler = MinMaxScaler(state_dim, stats.get(OBS_STATE))
        self.action_scaler = MinMaxScaler(action_dim, stats.get(ACTION))
        attention = self.make_attention(config, state_scaler, dataset_meta)
        self.model = PredictiveRNN(config, attention, state_scaler)
        self.ema_model = None
        if config.ema_decay > 0:
            # The config is shared, not copied: both models read the same settings.
            self.ema_model = copy.deepcopy(self.model, {id(config): config}).requires_grad_(False)
            self.register_buffer("ema_updates", torch.zeros((), dtype=torch.long))
        self.register_buffer("optimizer_steps", torch.zeros((), dtype=torch.long))
        self.reset()

    # Shown on the Hub model card that `lerobot-train --policy.repo_id=...` pushes.
    model_card_intro = ""

    def make_attention(self, config, state_scaler: MinMaxScaler, dataset_meta) -> nn.Module:
        raise NotImplementedError

    def generate_model_card(self, *args, **kwargs):
        """LeRobot's model card with a section naming the model and the paper it comes from."""
        card = super().generate_model_card(*args, **kwargs)
        card.text = f"{self.model_card_intro}\n\n{card.text}" if self.model_card_intro else card.text
        return card

    def get_optim_params(self) -> dict:
        return self.model.parameters()

    @property
    def acting_model(self) -> "PredictiveRNN":
        """The weights that act: the moving average (`ema_decay`) outside training, the raw weights in it."""
        return self.ema_model if self.ema_model is not None and not self.training else self.model

    @torch.no_grad()
    def update(self):
        """Called by lerobot-train after every optimiser step: move the weight average towards the weights."""
        if self.ema_model is None:
            return
        updates = int(self.ema_updates)
        decay = min(self.config.ema_decay, (1 + updates) / (10 + updates))
        averaged, current = list(self.ema_model.parameters()), list(self.model.parameters())
        torch._foreach_lerp_(averaged, current, 1.0 - decay)
        for averaged_buffer, buffer in zip(self.ema_model.buffers(), self.model.buffers(), strict=True):
            averaged_buffer.copy_(buffer)
        self.ema_updates += 1

    def use_averaged_weights(self) -> None:
        """Make the moving average the weights themselves and stop averaging, so that code which trains or
        inspects `policy.model` (the scripts/ analyses) works on the weights that act. No-op without one."""
        if self.ema_model is None:
            return
        self.model.load_state_dict(self.ema_model.state_dict())
        self.ema_model = None

    def reset(self):
        """Start a new episode for every env of the batch: zero LSTM state, no previous prediction."""
        self._hidden = None
        self._previous_state_prediction = None
        self.last_attention = None

    def _check_batch(self, batch: dict[str, Tensor]) -> None:
        cfg = self.config
        image = batch.get(cfg.image_key)
        state = batch.get(OBS_STATE)
        if image is None or state is None:
            missing = [k for k, v in ((cfg.image_key, image), (OBS_STATE, state)) if v is None]
            raise ValueError(
                f"The batch lacks {missing}; {cfg.type} needs the camera image and the robot state."
            )
        expected = tuple(cfg.image_features[cfg.image_key].shape)
        if tuple(image.shape[-3:]) != expected:
            raise ValueError(
                f"'{cfg.image_key}' has shape {tuple(image.shape[-3:])} but the policy was built for {expected} "
                "(channels, height, width). Record or render at that size (--env.observation_height/width)."
            )
        if state.shape[-1] != cfg.robot_state_feature.shape[0]:
            raise ValueError(
                f"'{OBS_STATE}' has width {state.shape[-1]} but the policy expects "
                f"{cfg.robot_state_feature.shape[0]} (tool-tip position + quaternion)."
            )
        check_finite(batch, (cfg.image_key, OBS_STATE, ACTION))

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        self._check_batch(batch)
        cfg = self.config
        images = batch[cfg.image_key]
        if images.ndim != 5:
            raise ValueError(
                f"Training needs sequences: '{cfg.image_key}' should be (batch, time, 3, H, W), got "
                f"{tuple(images.shape)}. lerobot-train builds them from the policy's delta indices."
            )
        frame_valid = ~batch[f"{cfg.image_key}_is_pad"] & ~batch[f"{OBS_STATE}_is_pad"]
        attention_weight = cfg.attention_loss_weight * s_curve(
            int(self.optimizer_steps), cfg.attention_loss_warmup_steps
        )
        losses = self.acting_model.loss(
            images,
            batch[OBS_STATE],
            batch[ACTION],
            frame_valid,
            ~batch[f"{ACTION}_is_pad"],
            attention_weight,
            self.action_base(batch[OBS_STATE][:, :-1]),
        )
        if self.training:
            self.optimizer_steps += 1
        return losses["loss"], {k: float(v.detach()) for k, v in losses.items() if k != "loss"}

    def action_base(self, measured_state: Tensor) -> Tensor | None:
        """What `residual_action` adds the action head's step to: the measured pose in the action's
        normalised units (None when the option is off)."""
        if not self.config.residual_action:
            return None
        return self.action_scaler.to_normalized(self.acting_model.state_scaler.to_raw(measured_state))

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """One control step for every env of the batch: (B, action_dim), normalised like the dataset's action.

        Only the action path runs (attention generator, LSTM, action head): the image branch and decoder
        serve training alone.
        """
        self._check_batch(batch)
        image, state = batch[self.config.image_key], batch[OBS_STATE]
        action_base = self.action_base(state)
        if self._hidden is not None and self._hidden[0].shape[0] != state.shape[0]:
            self.reset()  # a new vector batch
        ratio = self.config.input_mixing_ratio
        if self._previous_state_prediction is not None and ratio < 1.0:
            state = ratio * state + (1.0 - ratio) * self._previous_state_prediction
        model = self.acting_model
        points, maps = model.attend(image, state)
        action, self._hidden = model.act(points, state, self._hidden)
        if action_base is not None:
            action = action + action_base
        if ratio < 1.0:
            raw_action = self.action_scaler.to_raw(action)
            self._previous_state_prediction = model.state_scaler.to_normalized(raw_action)
        self.last_attention = {"points": points, "maps": maps}
        return action

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """A chunk of one step (B, 1, action_dim): the recurrence predicts one step ahead."""
        return self.select_action(batch)[:, None]


def make_predictive_rnn_pre_post_processors(
    config: PredictiveRNNConfig,
    dataset_stats: dict[str, dict[str, Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """LeRobot's standard pipelines for SARNN and TAIRNN: rename, batch, device and min-max normalisation of
    state and action on the way in; unnormalisation of the action and a move to the CPU on the way out."""
    return make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)
