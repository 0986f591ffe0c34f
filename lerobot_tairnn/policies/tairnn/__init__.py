from lerobot_tairnn.policies.tairnn.configuration_tairnn import TAIRNNConfig
from lerobot_tairnn.policies.tairnn.modeling_tairnn import TAIRNNPolicy
from lerobot_tairnn.policies.tairnn.processor_tairnn import make_tairnn_pre_post_processors

__all__ = ["TAIRNNConfig", "TAIRNNPolicy", "make_tairnn_pre_post_processors"]
