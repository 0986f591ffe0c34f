"""lerobot-tairnn: TAIRNN and SARNN policies and the forceps env for LeRobot.

Importing this package registers the `sarnn` and `tairnn` policy types and the `forceps` env type with
LeRobot's config registries; LeRobot's plugin discovery imports it through `lerobot_policy_tairnn`.
"""

import os

# Software EGL is what works headless here; respect a user's own choice (e.g. osmesa).
os.environ.setdefault("MUJOCO_GL", "egl")

from lerobot_tairnn.env_config import ForcepsEnvConfig  # noqa: E402
from lerobot_tairnn.policies.sarnn import SARNNConfig  # noqa: E402
from lerobot_tairnn.policies.tairnn import TAIRNNConfig  # noqa: E402

__all__ = ["ForcepsEnvConfig", "SARNNConfig", "TAIRNNConfig"]
