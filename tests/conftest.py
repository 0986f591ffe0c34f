"""Shared fixtures: a small dataset recorded by the real recorder, once per test session."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")  # nothing may come from the Hub in tests

import pytest  # noqa: E402

SMALL_REPO_ID = "local/test_forceps_small"


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory):
    """(repo_id, root) of a 3-episode pick-and-place dataset recorded by lerobot-tairnn-record."""
    from lerobot_tairnn.record import main

    root = tmp_path_factory.mktemp("datasets") / "small"
    main(
        [
            f"--dataset.repo_id={SMALL_REPO_ID}",
            f"--dataset.root={root}",
            "--dataset.num_episodes=3",
            "--seed=7",
        ]
    )
    return SMALL_REPO_ID, root
