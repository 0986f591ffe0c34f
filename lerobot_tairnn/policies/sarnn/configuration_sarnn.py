from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig

from lerobot_tairnn.predictive_rnn import PredictiveRNNConfig


@PreTrainedConfig.register_subclass("sarnn")
@dataclass
class SARNNConfig(PredictiveRNNConfig):
    """SARNN (Ichiwara et al.): attention points from the image alone, by a spatial softmax.

    The shared fields (sequence window, encoders, LSTM, loss weights, augmentation, optimiser) are documented
    on `PredictiveRNNConfig`.

    Args:
        spatial_softmax_temperature: temperature of the softmax over the key-point maps; the reference uses
            1e-4 (nearly a hard argmax) on its 58x58 maps.
    """

    spatial_softmax_temperature: float = 0.01

    def __post_init__(self):
        super().__post_init__()
        if self.spatial_softmax_temperature <= 0:
            raise ValueError(
                f"spatial_softmax_temperature must be positive, got {self.spatial_softmax_temperature}"
            )
