from lerobot_tairnn.policies.sarnn.configuration_sarnn import SARNNConfig
from lerobot_tairnn.policies.sarnn.modeling_sarnn import SARNNPolicy
from lerobot_tairnn.policies.sarnn.processor_sarnn import make_sarnn_pre_post_processors

__all__ = ["SARNNConfig", "SARNNPolicy", "make_sarnn_pre_post_processors"]
