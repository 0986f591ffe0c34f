from typing import Any

import torch

from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from lerobot_tairnn.policies.sarnn.configuration_sarnn import SARNNConfig


def make_sarnn_pre_post_processors(
    config: SARNNConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """LeRobot's standard pipelines: rename, batch, device and min-max normalisation of state and action on
    the way in; unnormalisation of the action and a move to the CPU on the way out."""
    return make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)
