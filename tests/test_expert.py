"""The scripted four-phase demonstrator completes the pick-and-place task."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gym_forceps import constants as C  # noqa: E402
from gym_forceps.env import ForcepsEnv  # noqa: E402
from gym_forceps.expert import APPROACH_STEPS, PHASES, ScriptedExpert, bezier, min_jerk  # noqa: E402


@pytest.fixture(scope="module")
def env():
    e = ForcepsEnv(task="pick_place", action_dim=8, obs_height=32, obs_width=32)
    yield e
    e.close()


def run_episode(env, seed, right_side_bias=False, area=None, approach_variation=1.0, **expert_kwargs):
    obs, info = env.reset(seed=seed, options={"initial_area": area} if area else None)
    expert = ScriptedExpert(
        env,
        seed=seed,
        right_side_bias=right_side_bias,
        approach_variation=approach_variation,
        **expert_kwargs,
    )
    expert.reset()
    sphere0 = env.sphere_position()
    log = {"phase": [], "distance_mm": [], "tip": [], "action": []}
    while not expert.done:
        action = expert.act(obs)
        log["phase"].append(expert.phase)
        obs, reward, terminated, truncated, info = env.step(action)
        log["distance_mm"].append(info["distance_mm"])
        log["tip"].append(obs["agent_pos"][:3])
        log["action"].append(action)
        assert len(log["phase"]) < 300
    return info, log, sphere0


@pytest.fixture(scope="module")
def episodes(env):
    return [run_episode(env, seed) for seed in range(6)]


def test_expert_places_the_sphere(env, episodes):
    successes = [info["is_success"] for info, _, _ in episodes]
    assert sum(successes) >= 5, successes
    info, log, _ = episodes[0]
    np.testing.assert_allclose(env.sphere_position()[:2], env.place_position()[:2], atol=C.PLACE_TOLERANCE)


def test_phases_lengths_and_approach(episodes):
    for _, log, _ in episodes:
        phases = log["phase"]
        assert set(phases) <= set(PHASES)
        assert phases[0] == "approach" and phases[-1] == "done"
        order = [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p]
        assert order == list(PHASES)
        seconds = len(phases) / C.CONTROL_FPS
        assert 6.5 <= seconds <= 9.5, seconds
        n_approach = phases.count("approach")
        assert 25 <= n_approach <= 45
        assert min(log["distance_mm"][:n_approach]) < 10.0
        actions = np.array(log["action"])
        assert actions.shape[1] == 8 and actions.dtype == np.float32
        # Smooth absolute commands: no jumps above 1 cm per step.
        assert np.abs(np.diff(actions[:, :3], axis=0)).max() < 0.01


def test_right_side_bias_changes_the_approach_side(env):
    def approach_side(seed, bias):
        _, log, sphere0 = run_episode(env, seed, right_side_bias=bias, area="III")
        n = log["phase"].count("approach")
        tips = np.array(log["tip"][n // 2 : n - 3])
        return float(np.mean(tips[:, 0] - sphere0[0]))

    biased = [approach_side(s, True) for s in range(3)]
    unbiased = [approach_side(s, False) for s in range(3, 6)]
    assert all(b > 0.003 for b in biased), biased
    assert np.mean(biased) > np.mean(unbiased) + 0.003, (biased, unbiased)


def test_approach_variation_zero_gives_every_episode_the_same_path_shape(env):
    """At 0 every approach is the middle of the default's ranges: 32 steps along the Bezier curve from the
    start to the sphere with no sideways swing, its second control point 22.5 mm above the sphere."""
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        start, sphere = obs["agent_pos"][:3].astype(np.float64), env.sphere_position()
        middle = bezier(
            start, start + (sphere - start) / 3 + [0, 0, 0.005], sphere + [0, 0, 0.0225], sphere, min_jerk(32)
        )
        _, log, _ = run_episode(env, seed, approach_variation=0.0)
        np.testing.assert_allclose(np.array(log["action"])[:32, :3], middle, atol=1e-6)
        assert min(log["distance_mm"][: log["phase"].count("approach")]) < 10.0
        _, default_log, _ = run_episode(env, seed)
        assert np.abs(np.array(default_log["action"])[:32, :3] - middle).max() > 0.002


def test_approach_variation_one_is_the_default_expert(env):
    _, log, _ = run_episode(env, 4)
    _, log_one, _ = run_episode(env, 4, approach_variation=1.0)
    np.testing.assert_array_equal(np.array(log["action"]), np.array(log_one["action"]))


def test_approach_variation_outside_zero_one_is_refused(env):
    with pytest.raises(ValueError, match="approach_variation must be in"):
        ScriptedExpert(env, seed=0, approach_variation=1.5)


def test_approach_steps_set_how_long_the_approach_takes(env):
    """The approach's phase is its duration plus a hold of 2-4 steps at the sphere; every duration ends there,
    and a long one is still far from the sphere half way through."""
    for steps in (20, 60):
        _, log, _ = run_episode(env, 1, approach_steps=(steps, steps))
        approach = log["phase"].count("approach")
        assert steps + 2 <= approach <= steps + 4, (steps, approach)
        assert log["distance_mm"][steps - 1] < 10.0 and log["distance_mm"][steps // 2 - 1] > 20.0


def test_default_approach_steps_is_the_default_expert(env):
    assert APPROACH_STEPS == (28, 37)
    _, log, _ = run_episode(env, 4)
    _, log_default, _ = run_episode(env, 4, approach_steps=(28, 37))
    np.testing.assert_array_equal(np.array(log["action"]), np.array(log_default["action"]))


@pytest.mark.parametrize("steps", [(40, 20), (1, 5), (20.5, 30), (20,)])
def test_bad_approach_steps_are_refused(env, steps):
    with pytest.raises(ValueError, match="approach_steps must be two whole numbers"):
        ScriptedExpert(env, seed=0, approach_steps=steps)
