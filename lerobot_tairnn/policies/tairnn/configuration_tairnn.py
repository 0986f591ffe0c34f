from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig

from lerobot_tairnn.layers import KEY_NORM_AXES, QUERY_POSITIONS
from lerobot_tairnn.predictive_rnn import PredictiveRNNConfig


@PreTrainedConfig.register_subclass("tairnn")
@dataclass
class TAIRNNConfig(PredictiveRNNConfig):
    """TAIRNN (Sec. II-B of the paper): attention points from a cross-attention whose queries come from the
    robot's own end-effector position in the camera frame and whose keys are image tokens.

    The shared fields (sequence window, encoders, LSTM, loss weights, augmentation, optimiser) are documented
    on `PredictiveRNNConfig`.

    Args:
        token_dim: C, the feature size of each token of the Token Encoder.
        camera_pose: the camera pose in the robot base frame, [x, y, z, qw, qx, qy, qz] with the camera axes
            in the OpenCV convention (x right, y down, z along the optical axis). None reads it from the
            dataset lerobot-tairnn-record wrote; a real-robot user sets it by flag. Saved with checkpoints.
        position_scale_m: camera-frame positions are centred on the data's mean and divided by this (m),
            so the query layers see inputs of order one.
        query_init_logit_std: initial spread of the attention logits Q K^T / sqrt(C) on layer-normalised
            keys, set through the initialisation of the k query layers' bias (without the LayerNorm the
            logits scale with the tokens' magnitude as well). 10 starts the maps peaked like SARNN's
            low-temperature spatial softmax. With the paper's per-token LayerNorm such peaks lock on
            arbitrary spots when trained on 45 or 135 demonstrations; a spread of 1 starts them soft and
            avoided that on one training seed of two (docs/results-history.md, "Why TAIRNN's default
            changed").
        query_position_init_logit_std: initial spread of the part of those logits that depends on the
            end-effector position, for a scaled camera-frame offset of length 1 (the std of the query
            weights). None keeps PyTorch's Xavier scale, about 100 times smaller than the bias part: the
            queries then start, and in our runs stay, blind to where the tool is.
        optimizer_lr_query_position: learning rate of the query layers' position weights (None: the
            policy's optimizer_lr, like every other parameter). Adam moves each weight by about its learning
            rate per step, so weights that start at Xavier's scale can grow only so far in a short run;
            scripts/tairnn_query_gradients.py measures what the loss asks of them.
        key_layer_norm: layer-normalise the keys as the paper's eq. 1 does. The default, false, keeps each
            token's feature magnitude, so the maps can find salient spots as SARNN's do: in our runs its maps
            locked on static spots on none of the seeds tried (four at 15 demonstrations, two at 45), where
            the per-token LayerNorm's did on some (README, "Why TAIRNN's keys have no
            LayerNorm by default"). configs/train_tairnn_paper.json keeps the paper's LayerNorm (with a
            spread of 1).
        key_norm_axes: what the keys' LayerNorm normalises over; the paper's eq. 1 does not say. "token":
            each token over its C features (the transformer convention; every key then has the same
            magnitude). "image": all N x C values of an image together (Ba et al.'s layer; GroupNorm with one
            group and a per-feature gain and bias), which keeps which tokens respond more strongly. Unused
            when key_layer_norm is false.
        point_temperature: how the attention points come from the maps A. The paper passes A "into the
            Spatial Soft-Argmax layer" as in the conventional approach, and that layer (SARNN's, here
            `spatial_softmax_temperature`) takes a softmax of its input over a temperature before the
            centroid: a value (SARNN's is 0.01) does that, which puts each point on its map's strongest
            peak. None takes the centroid of A itself, which lies between the peaks of a map that has
            several and is pulled towards the image centre by mass spread over the image. None is the
            default: at 0.01 three training seeds of five gave TAIRNN's best runs on 15 demonstrations and
            two locked their points on fixed spots, one with detach_attention_targets (README, "More
            attempts at 15 demonstrations"). With attention_spread_weight on as well, no point locked on five
            seeds of five, but the mean did not move beyond the seeds' noise.
        point_temperature_warmup_steps: with a point_temperature, the training points move from the maps'
            centroids to the Spatial Soft-Argmax's along an S-curve over these optimiser steps (0: the
            soft-argmax from the first step). A soft-argmax that is saturated from the start passes
            almost no gradient to the tokens away from each map's peak; the centroid's share does.
            Evaluation always uses the soft-argmax points; without a point_temperature it is an error.
            750 steps at 0.01 left one training seed of five locked (against two without) and made the good
            seeds worse; the mean did not move beyond noise.
        query_position: what the queries read. "end_effector" is the paper's: the tool-tip position in the
            camera frame. "constant" is an ablation of it: every frame's queries read the centre of the data's
            positions, so Q is the query layers' bias alone and the attention sees only the image. Set it at
            training to train TAIRNN without the robot's position in its attention, or at evaluation
            (`lerobot-eval --policy.query_position=constant`, `lerobot-tairnn-eval --policy.query_position=constant`)
            to measure how much a checkpoint's behaviour depends on where its queries think the tool is.
    """

    token_dim: int = 32
    camera_pose: list[float] | None = None
    position_scale_m: float = 0.05
    query_init_logit_std: float = 10.0
    query_position_init_logit_std: float | None = None
    optimizer_lr_query_position: float | None = None
    key_layer_norm: bool = False
    key_norm_axes: str = "token"
    point_temperature: float | None = None
    point_temperature_warmup_steps: int = 0
    query_position: str = "end_effector"

    def __post_init__(self):
        super().__post_init__()
        if self.query_position not in QUERY_POSITIONS:
            raise ValueError(
                f"--policy.query_position must be one of {QUERY_POSITIONS}, got {self.query_position!r}"
            )
        if self.point_temperature_warmup_steps < 0:
            raise ValueError(
                "--policy.point_temperature_warmup_steps must be 0 or more, got "
                f"{self.point_temperature_warmup_steps}"
            )
        if self.camera_pose is not None:
            validate_camera_pose(self.camera_pose)
        if self.key_norm_axes not in KEY_NORM_AXES:
            raise ValueError(
                f"--policy.key_norm_axes must be one of {KEY_NORM_AXES}, got {self.key_norm_axes!r}"
            )
        if self.optimizer_lr_query_position is not None and self.optimizer_lr_query_position <= 0:
            raise ValueError(
                "--policy.optimizer_lr_query_position must be positive (or None for --policy.optimizer_lr), got "
                f"{self.optimizer_lr_query_position}"
            )
        if self.position_scale_m <= 0:
            raise ValueError(f"position_scale_m must be positive, got {self.position_scale_m}")
        if self.point_temperature is not None and self.point_temperature <= 0:
            raise ValueError(
                f"--policy.point_temperature must be positive (or None for the maps' centroids), got "
                f"{self.point_temperature}"
            )
        if self.point_temperature_warmup_steps > 0 and self.point_temperature is None:
            # Without a soft-argmax the points are the centroids throughout: the warm-up would change nothing.
            raise ValueError(
                "--policy.point_temperature_warmup_steps moves the training points from the maps' centroids to "
                "the Spatial Soft-Argmax's, which needs --policy.point_temperature (e.g. 0.01); set it, or "
                "drop the warm-up."
            )


def validate_camera_pose(camera_pose) -> list[float]:
    """Check a camera pose is 7 finite numbers with a non-zero quaternion; return it as floats."""
    import math

    values = [float(v) for v in camera_pose]
    if len(values) != 7 or not all(math.isfinite(v) for v in values):
        raise ValueError(
            f"--policy.camera_pose must be 7 finite numbers [x, y, z, qw, qx, qy, qz], got {camera_pose}"
        )
    if math.sqrt(sum(v * v for v in values[3:])) < 1e-6:
        raise ValueError(f"--policy.camera_pose has a zero quaternion {values[3:]}; give a unit quaternion.")
    return values
