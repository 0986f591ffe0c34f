from torch import nn

from lerobot_tairnn.layers import ConvEncoder, SpatialSoftmaxAttention, xavier_init
from lerobot_tairnn.policies.sarnn.configuration_sarnn import SARNNConfig
from lerobot_tairnn.predictive_rnn import MinMaxScaler, PredictiveRNNPolicy


class SARNNPolicy(PredictiveRNNPolicy):
    """SARNN as a LeRobot policy: a key-point encoder and spatial soft-argmax give the attention points."""

    config_class = SARNNConfig
    name = "sarnn"

    def make_attention(self, config: SARNNConfig, state_scaler: MinMaxScaler, dataset_meta) -> nn.Module:
        encoder = ConvEncoder(config.encoder_channels, config.num_attention_points, config.encoder_strides)
        xavier_init(encoder)
        return SpatialSoftmaxAttention(encoder, config.spatial_softmax_temperature)
