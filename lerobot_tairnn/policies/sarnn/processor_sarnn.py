"""Processors of the sarnn policy: LeRobot's standard normalisation pipelines, shared with the other model."""

from lerobot_tairnn.predictive_rnn import make_predictive_rnn_pre_post_processors

# LeRobot looks this factory up by name (make_<type>_pre_post_processors).
make_sarnn_pre_post_processors = make_predictive_rnn_pre_post_processors
