"""keep_freed_cpu_memory: a policy built on the CPU makes glibc keep freed memory for reuse."""

import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc is Linux-only")

# Builds a SARNN on the CPU, then allocates and frees a training step's worth of large blocks a few times
# and prints the page faults of each round. Fresh process: the setting is process-wide.
CHILD = textwrap.dedent(
    """
    import resource, sys
    import torch
    from lerobot.configs import FeatureType, PolicyFeature
    from lerobot_tairnn.policies.sarnn import SARNNConfig, SARNNPolicy

    config = SARNNConfig(
        input_features={
            "observation.image": PolicyFeature(FeatureType.VISUAL, (3, 64, 64)),
            "observation.state": PolicyFeature(FeatureType.STATE, (7,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (7,))},
        device="cpu",
        keep_freed_cpu_memory=sys.argv[1] == "1",
    )
    SARNNPolicy(config)
    for _ in range(4):
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        blocks = [torch.ones(n << 20, dtype=torch.uint8) for n in (30, 12, 20, 6, 28, 3, 16)]
        del blocks
        print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
    """
)


def page_faults_per_round() -> dict[bool, list[int]]:
    """Page faults per round with the setting on (True) and off (False), the two children side by side."""
    children = {
        keep: subprocess.Popen(
            [sys.executable, "-c", CHILD, str(int(keep))], stdout=subprocess.PIPE, text=True
        )
        for keep in (True, False)
    }
    faults = {}
    for keep, child in children.items():
        out, _ = child.communicate()
        assert child.returncode == 0
        faults[keep] = [int(line) for line in out.split()]
    return faults


def test_a_cpu_policy_makes_later_steps_reuse_freed_memory_instead_of_faulting_it_in_again():
    faults = page_faults_per_round()
    kept, default = faults[True], faults[False]
    # The first round faults its ~115 MB in either way (about 29,000 pages of 4 KiB).
    assert kept[0] > 20_000 and default[0] > 20_000
    # Afterwards the kept heap serves the same blocks; glibc's default gives some back and faults them in again.
    assert sum(kept[1:]) < 0.2 * kept[0]
    assert sum(default[1:]) > 0.5 * default[0]
