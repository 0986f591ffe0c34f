"""Shared fixtures: a small dataset recorded by the real recorder, once per test session."""

import os
import tempfile

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")  # nothing may come from the Hub in tests

import numpy as np  # noqa: E402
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


def count_steel_grey_pixels(frame: np.ndarray) -> int:
    img = frame.astype(int)
    return int(((np.ptp(img, axis=-1) < 25) & (img.max(-1) > 60) & (img.max(-1) < 200)).sum())


@pytest.fixture
def steel_grey_pixels():
    """Counts a frame's pixels of the tool's grey steel (the mat is red, the sphere pale, the drape dark
    green): well over 50 with the tool in view, under 15 without it, at every disturbance level."""
    return count_steel_grey_pixels


@pytest.fixture
def load_script():
    """Loads a module of scripts/ (not a package) from its file: `load_script("seed_table")`."""
    import importlib.util
    from pathlib import Path

    def load(name: str):
        path = Path(__file__).parents[1] / "scripts" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load
