import torch
from torch import nn

from lerobot_tairnn.camera_info import camera_pose_from_dataset
from lerobot_tairnn.layers import CameraFrameTransform, ConvEncoder, StateQueriedCrossAttention, xavier_init
from lerobot_tairnn.policies.tairnn.configuration_tairnn import TAIRNNConfig, validate_camera_pose
from lerobot_tairnn.predictive_rnn import MinMaxScaler, PredictiveRNNPolicy, s_curve


class TAIRNNPolicy(PredictiveRNNPolicy):
    """TAIRNN as a LeRobot policy: a state-conditioned cross-attention gives the attention points."""

    config_class = TAIRNNConfig
    name = "tairnn"
    model_card_intro = (
        "## TAIRNN\n\nTask-Attentive Informed RNN: the TAIRNN paper's state-conditioned cross-attention inside "
        "SARNN's deep-predictive-learning framework (Ichiwara et al.), evaluated there on a forceps approach "
        "task with the Saroa surgical robot; packaged by lerobot-tairnn. A cross-attention whose queries come "
        "from the end-effector position in the camera frame selects k attention points; an LSTM predicts the "
        "next robot state, attention points and image."
    )

    def forward(self, batch):
        self.acting_model.attention.sharp_point_weight = s_curve(
            int(self.optimizer_steps), self.config.point_temperature_warmup_steps
        )
        return super().forward(batch)

    def get_optim_params(self):
        lr = self.config.optimizer_lr_query_position
        if lr is None:
            return super().get_optim_params()
        query_weight = self.model.attention.query_weight
        return [
            {"params": [p for p in self.model.parameters() if p is not query_weight]},
            {"params": [query_weight], "lr": lr},
        ]

    def make_attention(self, config: TAIRNNConfig, state_scaler: MinMaxScaler, dataset_meta) -> nn.Module:
        if config.camera_pose is None and dataset_meta is not None:
            config.camera_pose = camera_pose_from_dataset(dataset_meta)
        if config.camera_pose is None:
            raise ValueError(
                "TAIRNN needs the camera pose in the robot base frame to move the end-effector position into "
                "the camera frame, and the dataset does not record one. Pass "
                "--policy.camera_pose='[x, y, z, qw, qx, qy, qz]' (OpenCV camera axes), or record with "
                "lerobot-tairnn-record, which stores it."
            )
        config.camera_pose = validate_camera_pose(config.camera_pose)
        if config.robot_state_feature.shape[0] < 3:
            raise ValueError(
                "TAIRNN reads the end-effector position from the first 3 values of observation.state."
            )
        transform = CameraFrameTransform(config.camera_pose)
        with torch.no_grad():
            center = transform(state_scaler.to_raw(torch.zeros(state_scaler.low.shape))[:3])
        encoder = ConvEncoder(
            config.encoder_channels, config.token_dim, config.encoder_strides, config.encoder_padding_mode
        )
        xavier_init(encoder)
        return StateQueriedCrossAttention(
            encoder,
            config.token_dim,
            config.feature_map_shape,
            config.num_attention_points,
            transform,
            center,
            config.position_scale_m,
            config.query_init_logit_std,
            config.query_position_init_logit_std,
            config.key_layer_norm,
            config.key_norm_axes,
            config.point_temperature,
            config.query_position,
        )
