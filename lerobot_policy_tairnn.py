"""Discovery shim: LeRobot imports every distribution named `lerobot_policy_*` as a module."""

import lerobot_tairnn  # noqa: F401  (registers the sarnn/tairnn policies and the forceps env)
