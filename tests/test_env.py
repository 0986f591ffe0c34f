"""Behaviour of the gym_forceps environment (real MuJoCo physics and EGL rendering)."""

import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gym_forceps  # noqa: E402, F401  (registers the ids)
import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gym_forceps import constants as C  # noqa: E402
from gym_forceps.env import ForcepsEnv  # noqa: E402

INFO_KEYS = {
    "distance_mm",
    "min_distance_mm",
    "steps_to_min_distance",
    "is_success",
    "initial_area",
    "tool_in_view",
}


@pytest.fixture(scope="module")
def env():
    e = ForcepsEnv()
    yield e
    e.close()


def hold(env) -> np.ndarray:
    return env.tool_tip_pose().astype(np.float32)


def test_registered_ids_and_spaces():
    e = gym.make("gym_forceps/ForcepsApproach-v0")
    assert e.spec.max_episode_steps == 100
    assert gym.spec("gym_forceps/ForcepsPickPlace-v0").max_episode_steps == 250
    obs, info = e.reset(seed=0)
    assert obs["pixels"].shape == (64, 64, 3) and obs["pixels"].dtype == np.uint8
    assert obs["agent_pos"].shape == (7,) and obs["agent_pos"].dtype == np.float32
    assert e.observation_space.contains(obs)
    assert e.action_space.shape == (7,)
    assert abs(np.linalg.norm(obs["agent_pos"][3:]) - 1) < 1e-5 and obs["agent_pos"][3] >= 0
    assert e.unwrapped.metadata["render_fps"] == 18
    assert INFO_KEYS <= set(info)
    e.close()


def test_configurable_obs_size_and_action_dim():
    e = ForcepsEnv(obs_height=48, obs_width=80, action_dim=8, fps=10.0)
    obs, _ = e.reset(seed=1)
    assert obs["pixels"].shape == (48, 80, 3)
    assert e.action_space.shape == (8,)
    assert e.metadata["render_fps"] == 10
    assert e.camera_pose()["image_size"] == [48, 80]
    e.close()


def test_seed_determinism(env):
    def rollout(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        target = hold(env)
        for _ in range(3):
            target[:3] += [0.004, -0.002, -0.003]
            out.append(env.step(target)[0])
        return out

    a, b = rollout(7), rollout(7)
    for oa, ob in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa["pixels"], ob["pixels"])
        np.testing.assert_array_equal(oa["agent_pos"], ob["agent_pos"])
    c = rollout(8)
    assert not np.array_equal(a[0]["agent_pos"], c[0]["agent_pos"])


def test_initial_areas(env):
    h, w = env.obs_height, env.obs_width
    pixels = {}
    for area in C.AREA_NAMES:
        _, info = env.reset(seed=3, options={"initial_area": area})
        assert info["initial_area"] == area
        u, v, front = env.project_to_image(env.sphere_position())
        assert front[0]
        pixels[area] = (u[0], v[0])
    assert abs(pixels["I"][0] - w / 2) < 0.15 * w and abs(pixels["I"][1] - h / 2) < 0.15 * h
    assert pixels["II"][0] < w / 2 and pixels["II"][1] < h / 2
    assert pixels["III"][0] > w / 2 and pixels["III"][1] < h / 2
    assert pixels["IV"][0] > w / 2 and pixels["IV"][1] > h / 2
    assert pixels["V"][0] < w / 2 and pixels["V"][1] > h / 2
    # Without the option all areas occur; unknown option keys are ignored.
    seen = {env.reset(seed=s)[1]["initial_area"] for s in range(30)}
    assert seen == set(C.AREA_NAMES)
    _, info = env.reset(seed=4, options={"lerobot_new_rollout": True})
    assert info["initial_area"] in C.AREA_NAMES
    with pytest.raises(ValueError, match="initial_area"):
        env.reset(seed=4, options={"initial_area": "VI"})


def test_bad_actions_raise(env):
    env.reset(seed=0)
    good = hold(env)
    for bad, msg in [
        (np.r_[good[:6], np.nan], "finite"),
        (np.r_[np.inf, good[1:]], "finite"),
        (good[:6], "shape"),
        (np.r_[good, 0.5], "shape"),
        (np.r_[good[:3], 0, 0, 0, 0], "quaternion"),
    ]:
        with pytest.raises(ValueError, match=msg):
            env.step(bad)
    # A non-unit quaternion is normalised.
    scaled = good.copy()
    scaled[3:] *= 3.0
    obs = env.step(scaled)[0]
    assert abs(np.linalg.norm(obs["agent_pos"][3:]) - 1) < 1e-5


def test_targets_clipped_to_workspace(env):
    env.reset(seed=0)
    target = hold(env)
    target[:3] = [1.0, 0.0, -1.0]
    for _ in range(12):
        obs, *_ = env.step(target)
    pos = obs["agent_pos"][:3]
    np.testing.assert_allclose(pos[[0, 2]], [C.WORKSPACE_HIGH[0], C.WORKSPACE_LOW[2]], atol=1e-3)
    assert np.all(pos >= C.WORKSPACE_LOW - 1e-3) and np.all(pos <= C.WORKSPACE_HIGH + 1e-3)


def test_a_pushed_sphere_stops_near_where_the_push_left_it(env):
    # Sweep the open jaws sideways through the sphere (across the jaw-opening axis, so it cannot pass
    # between them), lift the tool clear, and wait: without rolling friction it rolled on for metres.
    obs, _ = env.reset(seed=3, options={"initial_area": "I"})
    quat, start = obs["agent_pos"][3:], env.sphere_position()
    tip = start + [0.0, 0.03, 0.003]
    for _ in range(15):
        env.step(np.r_[tip, quat].astype(np.float32))
    for _ in range(3):
        tip = tip - [0.0, 0.02, 0.0]
        env.step(np.r_[tip, quat].astype(np.float32))
    for _ in range(3):
        env.step(np.r_[tip + [0.0, 0.0, 0.05], quat].astype(np.float32))
    released = env.sphere_position()
    assert np.linalg.norm(released[:2] - start[:2]) > 0.005  # the sweep did push it
    for _ in range(80):
        env.step(np.r_[tip + [0.0, 0.0, 0.05], quat].astype(np.float32))
    assert np.linalg.norm(env.sphere_position()[:2] - released[:2]) < 0.03


def test_a_jaw_pinching_the_sphere_on_the_mat_pushes_it_at_the_tools_pace():
    # A policy's recorded rollout in which the open right jaw presses the sphere against the mat with the
    # tool almost still (tip ~5 mm above the mat). With stiff sphere contacts the solver cleared the overlap
    # in a few substeps and shot the sphere off at 1.1 m/s (60 mm per control step) to 14 cm away.
    replay = json.loads((Path(__file__).parent / "fixtures" / "pinch_actions.json").read_text())
    env = ForcepsEnv(distractors=replay["distractors"])
    try:
        env.reset(seed=replay["seed"], options={"initial_area": replay["initial_area"]})
        start = env.sphere_position()
        spheres, tips = [start], [env.tool_tip_pose()[:3]]
        for action in replay["actions"]:
            env.step(np.asarray(action, dtype=np.float32))
            spheres.append(env.sphere_position())
            tips.append(env.tool_tip_pose()[:3])
    finally:
        env.close()
    spheres, tips = np.array(spheres), np.array(tips)
    touched = np.linalg.norm(tips - start, axis=1).min()
    assert touched < C.SPHERE_RADIUS  # the replay does reach into the sphere
    sphere_step = np.linalg.norm(np.diff(spheres, axis=0), axis=1).max()
    tool_step = np.linalg.norm(np.diff(tips, axis=0), axis=1).max()
    assert sphere_step < tool_step + 0.005, (sphere_step, tool_step)
    assert np.linalg.norm(spheres[-1] - start) < 0.04


def test_info_every_step_reward_and_min_distance(env):
    _, info = env.reset(seed=2, options={"initial_area": "I"})
    assert info["steps_to_min_distance"] == 0 and info["min_distance_mm"] == info["distance_mm"]
    start = hold(env)
    goal = np.r_[env.sphere_position(), start[3:]].astype(np.float32)
    mins = [info["min_distance_mm"]]
    for i in range(1, 16):
        action = start.copy()
        action[:3] = start[:3] + min(1.0, i / 12) * (goal[:3] - start[:3])
        _, reward, terminated, truncated, info = env.step(action)
        assert INFO_KEYS <= set(info)
        assert reward >= 0 and not terminated
        assert reward == pytest.approx(max(0.0, 1 - info["distance_mm"] / 100))
        mins.append(info["min_distance_mm"])
    assert np.all(np.diff(mins) <= 0)
    assert info["min_distance_mm"] < 10 and info["is_success"]
    assert 0 < info["steps_to_min_distance"] <= 15
    # Moving away keeps the minimum and the success.
    for _ in range(3):
        _, _, _, _, info2 = env.step(start)
    assert info2["min_distance_mm"] == info["min_distance_mm"] and info2["is_success"]


def test_distractor_levels():
    images = {}
    for level in ("none", "paper", "strong"):
        e = ForcepsEnv(distractors=level)
        frames = [e.reset(seed=5, options={"initial_area": "I"})[0]["pixels"]]
        frames.append(e.reset(seed=6, options={"initial_area": "I"})[0]["pixels"])
        target = hold(e)
        frames.append(e.step(target)[0]["pixels"])
        frames.append(e.step(target)[0]["pixels"])
        images[level] = frames
        e.close()
    assert not np.array_equal(images["none"][0], images["paper"][0])
    assert not np.array_equal(images["paper"][0], images["strong"][0])
    # "paper" varies the look between episodes; "strong" also between steps of a still scene.
    diff = lambda a, b: np.abs(a.astype(int) - b.astype(int)).mean()  # noqa: E731
    assert diff(images["paper"][0], images["paper"][1]) > diff(images["none"][0], images["none"][1])
    assert diff(images["strong"][2], images["strong"][3]) > 0.2
    assert diff(images["paper"][2], images["paper"][3]) < 0.05
    with pytest.raises(ValueError, match="distractors"):
        ForcepsEnv(distractors="heavy")


@pytest.mark.filterwarnings("ignore:.*(symmetric and normalized|not having a spec).*")
def test_env_checker():
    from gymnasium.utils.env_checker import check_env

    e = ForcepsEnv(action_dim=8, task="pick_place")
    check_env(e, skip_render_check=False)
    e.close()


@pytest.mark.parametrize("vector", ["sync", "async"])
def test_vector_envs(vector):
    # "module:id" makes forkserver workers import gym_forceps (and so register its ids) themselves.
    fns = [lambda: gym.make("gym_forceps:gym_forceps/ForcepsApproach-v0") for _ in range(2)]
    if vector == "sync":
        venv = gym.vector.SyncVectorEnv(fns)
    else:
        venv = gym.vector.AsyncVectorEnv(fns, context="forkserver")
    obs, info = venv.reset(seed=[0, 1], options={"lerobot_new_rollout": True})
    assert obs["pixels"].shape == (2, 64, 64, 3)
    # LeRobot's rollout asks for these every step; a missing one would end every AsyncVectorEnv worker.
    assert venv.call("task_description") == ("Approach the sphere with the forceps.",) * 2
    assert venv.call("task") == ("approach",) * 2
    action = obs["agent_pos"].copy()
    for _ in range(3):
        obs, reward, terminated, truncated, info = venv.step(action)
    assert reward.shape == (2,) and np.all(reward >= 0)
    assert "distance_mm" in info and info["distance_mm"].shape == (2,)
    venv.close()


def test_camera_pose_matches_image():
    e = ForcepsEnv(obs_height=128, obs_width=128, distractors="none")
    e.reset(seed=0, options={"initial_area": "III"})
    pose = e.camera_pose()
    import json

    json.dumps(pose)
    t = np.array(pose["base_from_camera"])
    k = np.array(pose["intrinsics"])
    np.testing.assert_allclose(t[:3, :3].T @ t[:3, :3], np.eye(3), atol=1e-9)
    # Move the tool out of the way, then find the bright sphere in the image.
    target = hold(e)
    target[:3] = [-0.10, 0.10, 0.14]
    for _ in range(6):
        obs, *_, info = e.step(target)
    p_cam = t[:3, :3].T @ (e.sphere_position() - t[:3, 3])
    u, v = (k @ p_cam)[:2] / p_cam[2]
    img = obs["pixels"].astype(float)
    bright = (img[..., 1] > 150) & (img[..., 2] > 100)  # pale sphere against the red mat
    vs, us = np.nonzero(bright)
    assert len(us) > 10
    assert abs(us.mean() + 0.5 - u) < 3 and abs(vs.mean() + 0.5 - v) < 3
    u2, v2, _ = e.project_to_image(e.sphere_position())
    assert abs(u2[0] - u) < 1e-6 and abs(v2[0] - v) < 1e-6
    # The tool raised to the camera's height is out of the endoscope's view.
    assert not info["tool_in_view"]
    e.close()


def test_tool_in_view():
    e = ForcepsEnv()
    _, info = e.reset(seed=0)
    assert info["tool_in_view"]
    target = hold(e)
    target[:3] = [C.WORKSPACE_HIGH[0], 0.0, 0.02]
    for _ in range(6):
        *_, info = e.step(target)
    assert not info["tool_in_view"]
    e.close()


def test_hide_tool_from_step_leaves_the_tool_out_of_the_frames_only(steel_grey_pixels):
    shown, hidden = ForcepsEnv(), ForcepsEnv(hide_tool_from_step=2)
    frames = {}
    for name, e in (("shown", shown), ("hidden", hidden)):
        obs, info = e.reset(seed=3, options={"initial_area": "IV"})
        target = hold(e)
        target[:3] += [-0.01, 0.01, -0.01]
        steps = [(obs, info)] + [e.step(target)[::4] for _ in range(4)]
        frames[name] = steps
    for t, ((obs_s, info_s), (obs_h, info_h)) in enumerate(
        zip(frames["shown"], frames["hidden"], strict=True)
    ):
        # The tool still moves and reports its pose: only what the camera shows changes, from step 2 on.
        np.testing.assert_array_equal(obs_s["agent_pos"], obs_h["agent_pos"])
        assert info_s == info_h
        if t < 2:
            np.testing.assert_array_equal(obs_s["pixels"], obs_h["pixels"])
        else:
            assert steel_grey_pixels(obs_s["pixels"]) > 50 and steel_grey_pixels(obs_h["pixels"]) < 15
    shown.close()
    hidden.close()
    never = ForcepsEnv(hide_tool_from_step=0)
    assert steel_grey_pixels(never.reset(seed=3)[0]["pixels"]) < 15
    never.close()
    for bad in (-1, True):
        with pytest.raises(ValueError, match="hide_tool_from_step"):
            ForcepsEnv(hide_tool_from_step=bad)


def test_hide_tool_until_step_shows_the_tool_again_after_the_window(steel_grey_pixels):
    shown, window = ForcepsEnv(), ForcepsEnv(hide_tool_from_step=1, hide_tool_until_step=3)
    frames = {}
    for name, e in (("shown", shown), ("window", window)):
        obs, _ = e.reset(seed=3, options={"initial_area": "IV"})
        target = hold(e)
        target[:3] += [-0.01, 0.01, -0.01]
        frames[name] = [obs] + [e.step(target)[0] for _ in range(4)]
    for t, (obs_s, obs_w) in enumerate(zip(frames["shown"], frames["window"], strict=True)):
        np.testing.assert_array_equal(obs_s["agent_pos"], obs_w["agent_pos"])
        if t in (1, 2):
            assert steel_grey_pixels(obs_s["pixels"]) > 50 and steel_grey_pixels(obs_w["pixels"]) < 15
        else:  # before the window and from its end on, the very frames the tool is always shown in
            np.testing.assert_array_equal(obs_s["pixels"], obs_w["pixels"])
    shown.close()
    window.close()
    for start, until in ((None, 5), (4, 4), (4, 2), (0, True)):
        with pytest.raises(ValueError, match="hide_tool_until_step"):
            ForcepsEnv(hide_tool_from_step=start, hide_tool_until_step=until)


def test_lerobots_env_factory_passes_hide_tool_from_step_on(steel_grey_pixels):
    from lerobot.envs.factory import make_env

    from lerobot_tairnn.env_config import ForcepsEnvConfig

    envs = make_env(ForcepsEnvConfig(hide_tool_from_step=0), n_envs=1)
    (vector,) = envs["forceps"].values()
    obs, _ = vector.reset(seed=[0])
    assert vector.envs[0].unwrapped.hide_tool_from_step == 0 and steel_grey_pixels(obs["pixels"][0]) < 15
    vector.close()
    assert ForcepsEnvConfig().gym_kwargs["hide_tool_from_step"] is None
    with pytest.raises(ValueError, match="--env.hide_tool_from_step"):
        ForcepsEnvConfig(hide_tool_from_step=-3)
    window = ForcepsEnvConfig(hide_tool_from_step=10, hide_tool_until_step=20).gym_kwargs
    assert (window["hide_tool_from_step"], window["hide_tool_until_step"]) == (10, 20)
    with pytest.raises(ValueError, match="needs --env.hide_tool_from_step"):
        ForcepsEnvConfig(hide_tool_until_step=20)
    with pytest.raises(ValueError, match="must come after --env.hide_tool_from_step=10"):
        ForcepsEnvConfig(hide_tool_from_step=10, hide_tool_until_step=10)


def test_missing_gl_names_the_debian_packages(monkeypatch):
    import mujoco

    def broken(*args, **kwargs):
        raise ImportError("libEGL.so.1: cannot open shared object file")

    e = ForcepsEnv()
    monkeypatch.setattr(mujoco, "Renderer", broken)
    with pytest.raises(RuntimeError, match="libegl1 libegl-mesa0 libgl1-mesa-dri"):
        e.reset(seed=0)


def test_the_constants_hash_follows_the_values(monkeypatch):
    from gym_forceps.hashes import constants_sha256

    installed = constants_sha256()
    assert constants_sha256() == installed and len(installed) == 64
    monkeypatch.setattr(C, "CAMERA_POS", C.CAMERA_POS + np.array([0.0, 0.0, 0.001]))
    moved_camera = constants_sha256()
    monkeypatch.undo()
    monkeypatch.setattr(C, "AREA_HALF_SIZE", C.AREA_HALF_SIZE * 2)
    assert len({installed, moved_camera, constants_sha256()}) == 3


def test_the_code_hash_follows_the_code_not_its_comments_or_docstrings(tmp_path, monkeypatch):
    from importlib import resources

    from gym_forceps import hashes

    package = resources.files("gym_forceps")
    for name in hashes.CODE_MODULES:
        (tmp_path / f"{name}.py").write_text((package / f"{name}.py").read_text())
    monkeypatch.setattr(hashes.resources, "files", lambda _: tmp_path)
    installed = hashes.code_sha256()
    monkeypatch.undo()
    assert installed == hashes.code_sha256() and len(installed) == 64
    monkeypatch.setattr(hashes.resources, "files", lambda _: tmp_path)

    expert = tmp_path / "expert.py"
    source = expert.read_text()
    commented = source.replace('"""', '"""Reworded. ', 1) + "\n# a comment\n\n\n"
    expert.write_text(commented)
    assert hashes.code_sha256() == installed
    expert.write_text(source + "\nAPPROACH_SPEED_SCALE = 1.01\n")
    assert hashes.code_sha256() != installed


def test_a_hash_listed_as_equivalent_counts_as_the_installed_one(monkeypatch):
    from gym_forceps import hashes

    installed = hashes.simulation_hashes()
    assert hashes.compare_hashes(installed) == ([], [])
    for key, versions in hashes.EQUIVALENT_HASHES.items():
        assert key in hashes.HASHED_PARTS and installed[key] not in versions
    older = {**installed, "code_sha256": "a" * 64}
    differing, _ = hashes.compare_hashes(older)
    assert len(differing) == 1 and "the simulation and expert code" in differing[0]
    monkeypatch.setitem(hashes.EQUIVALENT_HASHES, "code_sha256", {"a" * 64: "an added option"})
    assert hashes.compare_hashes(older) == ([], [])
    other_scene = {**older, "scene_sha256": "a" * 64}  # listed for the code hash only
    assert hashes.compare_hashes(other_scene)[0]
