from torch import nn

from lerobot_tairnn.layers import ConvEncoder, SpatialSoftmaxAttention, xavier_init
from lerobot_tairnn.policies.sarnn.configuration_sarnn import SARNNConfig
from lerobot_tairnn.predictive_rnn import MinMaxScaler, PredictiveRNNPolicy


class SARNNPolicy(PredictiveRNNPolicy):
    """SARNN as a LeRobot policy: a key-point encoder and spatial soft-argmax give the attention points."""

    config_class = SARNNConfig
    name = "sarnn"
    model_card_intro = (
        "## SARNN\n\nSpatial Attention RNN (Ichiwara et al., *Spatial Attention Point Network for Deep-learning-"
        "based Robust Autonomous Robot Motion Generation*; reference implementation: "
        "[EIPL](https://github.com/ogata-lab/eipl)), the baseline of the TAIRNN paper, packaged by "
        "lerobot-tairnn: attention points from the image alone (spatial softmax), an LSTM predicting the "
        "next robot state, attention points and image."
    )

    def make_attention(self, config: SARNNConfig, state_scaler: MinMaxScaler, dataset_meta) -> nn.Module:
        encoder = ConvEncoder(
            config.encoder_channels,
            config.num_attention_points,
            config.encoder_strides,
            config.encoder_padding_mode,
        )
        xavier_init(encoder)
        return SpatialSoftmaxAttention(encoder, config.spatial_softmax_temperature)
