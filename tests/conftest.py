"""Shared fixtures: a small dataset recorded by the real recorder, once per test session."""

import os
import tempfile

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")  # nothing may come from the Hub in tests

import pytest  # noqa: E402

SMALL_REPO_ID = "local/test_forceps_small"


@pytest.fixture(scope="session", autouse=True)
def temporary_files_in_pytest_basetemp(tmp_path_factory):
    """Point the temporary folder of this process and of the commands the tests start into pytest's
    basetemp, which pytest prunes: LeRobot 0.6.1 leaves a copy there of every saved policy config it loads."""
    folder = str(tmp_path_factory.mktemp("tmpdir"))  # the basetemp itself stays in the system's folder
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("TMPDIR", folder)
        patch.setattr(tempfile, "tempdir", folder)
        yield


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
