"""`lerobot-tairnn-record`: real env, real expert, real LeRobot datasets reopened with `LeRobotDataset`."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")  # a broken local dataset must fail, not try the Hub

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gym_forceps.hashes import code_sha256, constants_sha256, scene_sha256  # noqa: E402
from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata  # noqa: E402
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

from lerobot_tairnn.camera_info import camera_pose_from_dataset, read_camera_info  # noqa: E402
from lerobot_tairnn.record import (  # noqa: E402
    CHECKPOINT_DIR,
    POSE_NAMES,
    TASK_DESCRIPTION,
    main,
    recorder_sha256,
    repair_dataset,
)
from lerobot_tairnn.training_jobs import child_env  # noqa: E402

REPO_ID = "local/test_forceps_record"
SEED = 3
CLI = shutil.which("lerobot-tairnn-record") or str(Path(sys.executable).parent / "lerobot-tairnn-record")


def cli_args(root: Path, num_episodes: int, *extra: str) -> list[str]:
    return [
        f"--dataset.repo_id={REPO_ID}",
        f"--dataset.root={root}",
        f"--dataset.num_episodes={num_episodes}",
        f"--seed={SEED}",
        *extra,
    ]


def saved_episodes(root: Path) -> int:
    """Episodes the recorder has checkpointed (it lists them in camera_info.json after finalize)."""
    try:
        return len(read_camera_info(root)["recording"]["episodes"])
    except (TypeError, KeyError, json.JSONDecodeError, FileNotFoundError):
        return 0


def start_recorder(root: Path, num_episodes: int) -> subprocess.Popen:
    return subprocess.Popen(
        [CLI, *cli_args(root, num_episodes)],
        # faulthandler prints every thread's stack on SIGABRT: what a recorder that hangs was waiting on.
        env=child_env(HF_HUB_OFFLINE="1", PYTHONFAULTHANDLER="1"),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def wait_for_episodes(proc: subprocess.Popen, root: Path, count: int, timeout_s: float = 120) -> None:
    deadline = time.monotonic() + timeout_s
    while saved_episodes(root) < count:
        if proc.poll() is not None:
            pytest.fail(f"recorder exited early ({proc.returncode}):\n{proc.stdout.read()[-3000:]}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("recorder saved no episode in time")
        time.sleep(0.05)


def trajectories(ds: LeRobotDataset) -> dict[int, dict[str, np.ndarray]]:
    table = ds.hf_dataset.with_format(None).data.table
    episode_index = table.column("episode_index").to_numpy()
    out = {}
    for key in ("observation.state", "action"):
        values = np.asarray(table.column(key).to_pylist(), dtype=np.float32)
        for ep in np.unique(episode_index):
            out.setdefault(int(ep), {})[key] = values[episode_index == ep]
    return out


def file_snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*")}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> tuple[Path, str]:
    """Two episodes recorded through the installed console script."""
    root = tmp_path_factory.mktemp("record") / "ds"
    proc = subprocess.run(
        [CLI, *cli_args(root, 2)],
        env=child_env(HF_HUB_OFFLINE="1"),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    return root, proc.stdout


def test_dataset_layout(recorded):
    root, stdout = recorded
    assert f'LeRobotDataset("{REPO_ID}", root="{root}")' in stdout
    assert "episodes: 2" in stdout
    ds = LeRobotDataset(REPO_ID, root=root)
    assert ds.num_episodes == 2 and ds.fps == 18 and ds.meta.robot_type == "forceps_sim"
    image = ds.features["observation.image"]
    assert image["dtype"] == "video"  # the recorder's default (see bench_image_storage.py)
    assert tuple(image["shape"]) == (64, 64, 3) and image["names"] == ["height", "width", "channels"]
    for key in ("observation.state", "action"):
        assert ds.features[key]["dtype"] == "float32"
        assert tuple(ds.features[key]["shape"]) == (7,) and ds.features[key]["names"] == POSE_NAMES
    item = ds[0]
    assert item["observation.image"].shape == (3, 64, 64)
    assert item["task"] == TASK_DESCRIPTION
    assert not (root / CHECKPOINT_DIR).exists() and not (root / "images").exists()


def test_torchcodec_and_pyav_decode_the_same_frames(recorded):
    """Runs train identically whichever decoder LeRobot picks (torchcodec where FFmpeg is installed)."""
    from lerobot.utils.import_utils import get_safe_default_video_backend

    if get_safe_default_video_backend() != "torchcodec":
        pytest.skip("torchcodec cannot load here (scripts/check_video_decoder.sh)")
    root, _ = recorded
    offsets = [i / 18 for i in range(-5, 2)]  # a window that starts before the episode: padded frames
    windows = {
        backend: LeRobotDataset(
            REPO_ID, root=root, video_backend=backend, delta_timestamps={"observation.image": offsets}
        )
        for backend in ("pyav", "torchcodec")
    }
    for idx in range(len(windows["pyav"])):
        a, b = (windows[backend][idx]["observation.image"] for backend in ("pyav", "torchcodec"))
        assert a.shape == (len(offsets), 3, 64, 64) and a.equal(b), f"frame window {idx} differs"


def test_action_is_the_commanded_next_pose(recorded):
    ds = LeRobotDataset(REPO_ID, root=recorded[0])
    for episode in trajectories(ds).values():
        state, action = episode["observation.state"], episode["action"]
        assert len(state) > 10
        position_error_m = np.abs(action[:-1, :3] - state[1:, :3]).max()
        assert position_error_m < 1e-3, f"action[t] is {position_error_m * 1e3:.2f} mm from state[t+1]"
        # Quaternions: q and -q are the same rotation.
        dot = np.abs((action[:-1, 3:] * state[1:, 3:]).sum(axis=1))
        assert dot.min() > 0.999
        assert np.abs(action[:-1, :3] - state[:-1, :3]).max() > 0  # the expert does move the tool


def test_camera_info(recorded):
    root = recorded[0]
    pose = camera_pose_from_dataset(LeRobotDatasetMetadata(REPO_ID, root=root))
    assert pose == camera_pose_from_dataset(root)
    assert len(pose) == 7 and all(isinstance(v, float) for v in pose)
    assert np.linalg.norm(pose[3:]) == pytest.approx(1.0, abs=1e-6)

    import gym_forceps  # noqa: F401
    import gymnasium as gym

    env = gym.make("gym_forceps/ForcepsPickPlace-v0", obs_height=64, obs_width=64, distractors="paper")
    expected = env.unwrapped.camera_pose()
    env.close()
    info = read_camera_info(root)
    assert pose == pytest.approx(expected["position"] + expected["quaternion_wxyz"])
    assert np.allclose(info["camera"]["intrinsics"], expected["intrinsics"])
    assert info["env"]["task"] == "ForcepsPickPlace-v0" and info["env"]["distractors"] == "paper"
    assert [e["episode_index"] for e in info["recording"]["episodes"]] == [0, 1]
    assert info["env"]["initial_areas"] == "random"
    assert info["env"]["approach_variation"] == 1.0
    assert info["env"]["approach_steps"] == [28, 37]
    assert info["env"]["scene_sha256"] == scene_sha256()
    assert info["env"]["constants_sha256"] == constants_sha256()
    assert info["env"]["code_sha256"] == code_sha256()
    assert info["recording"]["recorder_sha256"] == recorder_sha256()
    assert all(e["initial_area"] in ("I", "II", "III", "IV", "V") for e in info["recording"]["episodes"])
    assert camera_pose_from_dataset(root.parent) is None  # not a dataset: no pose


def test_existing_dataset_without_resume_is_left_intact(recorded):
    root = recorded[0]
    before = file_snapshot(root)
    with pytest.raises(SystemExit, match="already holds a LeRobot dataset"):
        main(cli_args(root, 3))
    assert file_snapshot(root) == before
    assert LeRobotDataset(REPO_ID, root=root).num_episodes == 2


@pytest.mark.parametrize(
    "flag, message",
    [
        ("--env.observation_height=32", "shape"),
        ("--env.fps=10", "fps"),
        ("--dataset.use_videos=false", "use_videos"),
        ("--env.distractors=strong", "distractors"),
        ("--env.initial_areas=cycle", "initial_areas"),
        ("--expert.approach_variation=0", "approach_variation"),
        ("--expert.approach_steps=[20, 60]", "approach_steps"),
        ("--env.hide_tool_from_step=0", "hide_tool_from_step"),
        (f"--seed={SEED + 1}", rf"seed {SEED} != --seed={SEED + 1} \(pass --seed={SEED}"),
    ],
)
def test_resume_with_other_settings_is_refused(recorded, flag, message):
    root = recorded[0]
    before = file_snapshot(root)
    with pytest.raises(SystemExit, match=message):
        main(cli_args(root, 3, "--resume=true", flag))
    assert file_snapshot(root) == before


def test_cycle_of_initial_areas_continues_on_resume(tmp_path):
    root = tmp_path / "cycle"
    main(cli_args(root, 2, "--env.initial_areas=cycle"))
    main(cli_args(root, 3, "--env.initial_areas=cycle", "--resume=true"))
    info = read_camera_info(root)
    assert [e["initial_area"] for e in info["recording"]["episodes"]] == ["I", "II", "III"]
    assert LeRobotDataset(REPO_ID, root=root).num_episodes == 3


@pytest.mark.parametrize(
    "key, message",
    [
        ("scene_sha256", "another version of the forceps scene"),
        ("constants_sha256", "another version of the simulation constants"),
        ("code_sha256", "another version of the simulation and expert code"),
        ("recorder_sha256", "another version of the recorder"),
    ],
)
def test_resume_refuses_a_dataset_recorded_on_another_scene_and_changes_nothing(
    recorded, tmp_path, key, message
):
    root = tmp_path / "old_scene"
    shutil.copytree(recorded[0], root)
    info_path = root / "meta" / "camera_info.json"
    info = json.loads(info_path.read_text())
    info["recording" if key == "recorder_sha256" else "env"][key] = "0" * 64
    info_path.write_text(json.dumps(info))
    before = file_snapshot(root)
    with pytest.raises(SystemExit, match=message):
        main(cli_args(root, 3, "--resume=true"))
    assert file_snapshot(root) == before


def test_a_dataset_from_an_equivalent_earlier_version_is_reused(recorded, tmp_path):
    """An edit that only added an option lists the hashes it replaced: their datasets resume and are reused."""
    from gym_forceps.hashes import EQUIVALENT_HASHES

    from lerobot_tairnn.record import EQUIVALENT_RECORDER_SHA256, simulation_mismatch

    root = tmp_path / "earlier"
    shutil.copytree(recorded[0], root)
    info_path = root / "meta" / "camera_info.json"
    info = json.loads(info_path.read_text())
    info["env"]["code_sha256"] = next(iter(EQUIVALENT_HASHES["code_sha256"]))
    info["recording"]["recorder_sha256"] = next(iter(EQUIVALENT_RECORDER_SHA256))
    info_path.write_text(json.dumps(info))
    assert simulation_mismatch(root) is None
    main(cli_args(root, 3, "--resume=true"))
    assert LeRobotDataset(REPO_ID, root=root).num_episodes == 3
    assert recorder_sha256() not in EQUIVALENT_RECORDER_SHA256


def test_dataset_from_before_initial_areas_resumes_as_random(recorded, tmp_path):
    root = tmp_path / "legacy"
    shutil.copytree(recorded[0], root)
    info_path = root / "meta" / "camera_info.json"
    info = json.loads(info_path.read_text())
    legacy_keys = ("initial_areas", "approach_variation", "approach_steps")
    for key in (*legacy_keys, "scene_sha256", "constants_sha256", "code_sha256"):
        del info["env"][key]
    del info["recording"]["recorder_sha256"]
    info_path.write_text(json.dumps(info))
    with pytest.raises(SystemExit, match="initial_areas"):
        main(cli_args(root, 3, "--resume=true", "--env.initial_areas=cycle"))
    main(cli_args(root, 3, "--resume=true"))
    assert LeRobotDataset(REPO_ID, root=root).num_episodes == 3


def test_the_recorder_hash_follows_what_shapes_the_data(monkeypatch):
    from lerobot_tairnn import record

    installed = recorder_sha256()
    assert len(installed) == 64
    monkeypatch.setattr(record, "describe_dataset", lambda repo_id, root: "")  # not data: hash unchanged
    assert recorder_sha256() == installed

    def episode_seed(base_seed: int, episode_index: int, attempt: int) -> int:
        """Reworded: docstrings and comments do not count."""
        # a comment
        seeds = np.random.SeedSequence([base_seed, episode_index, attempt])
        return int(seeds.generate_state(1)[0] & 0x7FFFFFFF)

    reworded = episode_seed
    monkeypatch.setattr(record, "episode_seed", reworded)
    restated = recorder_sha256()  # the body is written differently: another syntax tree

    def episode_seed(base_seed: int, episode_index: int, attempt: int) -> int:  # noqa: F811
        seeds = np.random.SeedSequence([base_seed, episode_index, attempt])
        return int(seeds.generate_state(1)[0] & 0x7FFFFFFF)

    monkeypatch.setattr(record, "episode_seed", episode_seed)
    assert recorder_sha256() == restated  # same tree as `reworded` without its docstring and comment
    assert restated != installed


def test_demonstrations_with_the_tool_hidden_keep_the_experts_states_and_actions(recorded, tmp_path):
    root = tmp_path / "hidden"
    main(cli_args(root, 1, "--env.hide_tool_from_step=5", "--env.hide_tool_until_step=9"))
    env = read_camera_info(root)["env"]
    assert (env["hide_tool_from_step"], env["hide_tool_until_step"]) == (5, 9)
    hidden, shown = LeRobotDataset(REPO_ID, root=root), LeRobotDataset(REPO_ID, root=recorded[0])
    for key in ("observation.state", "action"):
        np.testing.assert_array_equal(trajectories(hidden)[0][key], trajectories(shown)[0][key])
    # Pixels that differ by more than the video codec's noise from the recording with the tool in view:
    # none before step 5, the tool's and its shadow's over steps 5-8, and once it is back at step 9 only the
    # codec's residue of that change (44 pixels in the first frame back, then none).
    changed = [
        int(((hidden[i]["observation.image"] - shown[i]["observation.image"]).abs().amax(0) > 40 / 255).sum())
        for i in range(12)
    ]
    assert (
        max(changed[:5]) == 0 and min(changed[5:9]) > 200 and max(changed[9:]) < 100 and changed[-1] == 0
    ), changed
    with pytest.raises(SystemExit) as err:
        main(cli_args(tmp_path / "bad", 1, "--env.hide_tool_from_step=-1"))
    assert str(err.value).startswith(
        "lerobot-tairnn-record: --env.hide_tool_from_step must be a control step >= 0"
    )
    with pytest.raises(SystemExit, match="hide_tool_until_step=9 needs --env.hide_tool_from_step"):
        main(cli_args(tmp_path / "bad", 1, "--env.hide_tool_until_step=9"))
    with pytest.raises(SystemExit, match=r"^lerobot-tairnn-record: `seed`: Couldn't parse 'x' into an int$"):
        main(cli_args(tmp_path / "bad", 1, "--seed=x"))
    assert not (tmp_path / "bad").exists()


def test_bad_initial_areas_is_refused(tmp_path):
    with pytest.raises(SystemExit) as err:
        main(cli_args(tmp_path / "ds", 1, "--env.initial_areas=corners"))
    assert "--env.initial_areas must be one of" in str(err.value)
    assert not (tmp_path / "ds").exists()


def test_bad_approach_variation_is_refused(tmp_path):
    with pytest.raises(SystemExit) as err:
        main(cli_args(tmp_path / "ds", 1, "--expert.approach_variation=2"))
    assert "--expert.approach_variation must be in [0, 1]" in str(err.value)
    assert not (tmp_path / "ds").exists()


def test_bad_approach_steps_are_refused(tmp_path):
    with pytest.raises(SystemExit) as err:
        main(cli_args(tmp_path / "ds", 1, "--expert.approach_steps=[60, 20]"))
    assert "--expert.approach_steps must be two whole numbers" in str(err.value)
    assert "--expert.approach_steps='[20, 60]'" in str(err.value)
    with pytest.raises(SystemExit) as err:
        main(cli_args(tmp_path / "ds", 1, "--expert.approach_steps=[20, 200]"))
    assert "past the task's 250 steps; keep high at 130 or below" in str(err.value)
    assert not (tmp_path / "ds").exists()


def test_bad_roots(tmp_path):
    with pytest.raises(SystemExit, match="Drop --resume"):
        main(cli_args(tmp_path / "missing", 1, "--resume=true"))
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "notes.txt").write_text("not a dataset")
    with pytest.raises(SystemExit, match="not a LeRobot dataset"):
        main(cli_args(tmp_path / "junk", 1))
    with pytest.raises(SystemExit, match="not a LeRobot dataset"):
        main(cli_args(tmp_path / "junk", 1, "--resume=true"))
    assert (tmp_path / "junk" / "notes.txt").read_text() == "not a dataset"


def test_sigkill_then_resume_completes_identically(recorded, tmp_path):
    """A hard kill after the first episode keeps it; --resume appends the rest with the same seeds."""
    root = tmp_path / "killed"
    proc = start_recorder(root, num_episodes=4)
    wait_for_episodes(proc, root, 1)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    proc.stdout.close()

    kept = LeRobotDataset(REPO_ID, root=root)
    assert kept.num_episodes >= 1
    kept[len(kept) - 1]

    main(cli_args(root, 2, "--resume=true"))
    resumed = LeRobotDataset(REPO_ID, root=root)
    assert resumed.num_episodes == 2
    reference = trajectories(LeRobotDataset(REPO_ID, root=recorded[0]))
    got = trajectories(resumed)
    for ep in (0, 1):  # same --seed, other process, resumed half way: identical states and actions
        for key in ("observation.state", "action"):
            np.testing.assert_array_equal(got[ep][key], reference[ep][key])
    # The camera info survives LeRobot's own writes on resume and lists the same episode seeds.
    assert (
        read_camera_info(root)["recording"]["episodes"]
        == read_camera_info(recorded[0])["recording"]["episodes"]
    )
    assert camera_pose_from_dataset(resumed.meta) == camera_pose_from_dataset(recorded[0])


def test_ctrl_c_keeps_saved_episodes(tmp_path):
    root = tmp_path / "interrupted"
    # Far more episodes than the interrupt waits for: a fast machine must not finish before the signal.
    requested = 40
    proc = start_recorder(root, num_episodes=requested)
    wait_for_episodes(proc, root, 1)
    proc.send_signal(signal.SIGINT)
    try:
        output, _ = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:  # twice in about fifty runs while the handler raised (test below)
        proc.send_signal(signal.SIGABRT)
        output, _ = proc.communicate(timeout=30)
        pytest.fail(f"the recorder did not stop within 60 s of SIGINT; its threads:\n{output[-8000:]}")
    assert proc.returncode == 130, output[-3000:]
    assert "Rerun with --resume=true" in output
    ds = LeRobotDataset(REPO_ID, root=root)
    assert 1 <= ds.num_episodes < requested
    assert repair_dataset(root) == []  # a graceful stop leaves nothing to repair


def test_a_signal_inside_a_finalizer_still_stops_the_recorder():
    """The once-in-fifty hang of the test above: a signal that lands while a finalizer runs (a replaced
    dataset's, say) must not be lost, as a KeyboardInterrupt raised inside one is ("Exception ignored")."""
    from lerobot_tairnn.record import InterruptGuard

    class SignalledWhileFinalized:
        def __del__(self):
            signal_self()  # the handler runs inside the finalizer

    def signal_self():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)

    with InterruptGuard() as guard:
        SignalledWhileFinalized()  # dropped at once: its finalizer runs and takes the signal
        with pytest.raises(KeyboardInterrupt, match="signal 2"):
            guard.check()
    written = False
    with InterruptGuard() as guard, pytest.raises(KeyboardInterrupt):
        with guard.critical():
            signal_self()
            guard.check()  # held back while the episode is written...
            written = True
    assert written  # ...and raised on leaving
    with InterruptGuard() as guard:
        signal_self()  # pending, for the next check
        with pytest.raises(KeyboardInterrupt):
            signal_self()  # a second signal raises at once, for a recorder stuck where it never checks


def test_repair_after_kill_inside_save_episode(recorded, tmp_path):
    """Recreate what a kill in episode 1's save_episode() leaves, and check the repair keeps episode 0."""
    root = tmp_path / "torn"
    shutil.copytree(recorded[0], root)
    ep0_frames = LeRobotDataset(REPO_ID, root=root).meta.episodes[0]["length"]
    info = json.loads((root / "meta" / "info.json").read_text())
    # The checkpoint copy as of episode 0; then episode 1's files half written and info.json torn.
    (root / CHECKPOINT_DIR).mkdir()
    (root / CHECKPOINT_DIR / "info.json").write_text(
        json.dumps({**info, "total_episodes": 1, "total_frames": ep0_frames})
    )
    (root / "meta" / "episodes" / "chunk-000" / "file-001.parquet").unlink()  # never flushed
    data_1 = root / "data" / "chunk-000" / "file-001.parquet"
    data_1.write_bytes(data_1.read_bytes()[:-100])  # no footer
    (root / "meta" / "info.json").write_text('{"codebase_version": "v3.0", "fp')
    (root / "images" / "observation.image" / "episode-000002").mkdir(parents=True)
    (root / "tmpabc123").mkdir()

    actions = repair_dataset(root)
    assert any("restored meta/info.json" in a for a in actions), actions
    ds = LeRobotDataset(REPO_ID, root=root)
    assert ds.num_episodes == 1 and len(ds) == ep0_frames
    assert ds.meta.stats["action"]["count"][0] == ep0_frames
    assert not data_1.exists() and not (root / "images").exists() and not (root / "tmpabc123").exists()
    assert repair_dataset(root) == []


def test_compare_recordings_tells_equivalent_data_from_other_data(recorded, tmp_path, capsys, load_script):
    """scripts/compare_recordings.py: another hash with the same data is an entry to list; other data is not."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from gym_forceps.hashes import EQUIVALENT_HASHES

    compare = load_script("compare_recordings")
    old = tmp_path / "old"
    shutil.copytree(recorded[0], old)
    info_path = old / "meta" / "camera_info.json"
    info = json.loads(info_path.read_text())
    info["env"]["code_sha256"] = "a" * 64
    del info["env"]["hide_tool_from_step"]  # an option the earlier version did not have
    info_path.write_text(json.dumps(info))
    assert compare.main(["--roots", str(old), str(recorded[0])]) == 0
    out = capsys.readouterr().out
    assert "identical data/chunk-000/file-000.parquet" in out
    assert "env.hide_tool_from_step only in the second" in out
    assert (
        f"add to EQUIVALENT_HASHES['code_sha256'] in envs/gym_forceps/hashes.py:\n    \"{'a' * 64}\"" in out
    )

    data = old / "data" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(data)
    actions = table.column("action").to_pylist()
    actions[5][0] += 1e-6
    column = pa.array(actions, type=table.schema.field("action").type)
    pq.write_table(table.set_column(table.schema.get_field_index("action"), "action", column), data)
    videos = old / "videos" / "observation.image" / "chunk-000"
    (videos / "file-000.mp4").write_bytes((videos / "file-001.mp4").read_bytes())  # episode 1's frames
    info["env"]["code_sha256"] = next(iter(EQUIVALENT_HASHES["code_sha256"]))
    info["env"]["distractors"] = "strong"
    info_path.write_text(json.dumps(info))
    assert compare.main(["--roots", str(old), str(recorded[0])]) == 1
    out = capsys.readouterr().out
    assert "DIFFERS   data/chunk-000/file-000.parquet: column 'action' first differs at row 5" in out
    assert "DIFFERS   meta/camera_info.json: env.distractors: 'strong' against 'paper'" in out
    assert (
        "DIFFERS   videos/observation.image/chunk-000/file-000.mp4: " in out and "hold different data" in out
    )
    assert "is listed as equivalent in EQUIVALENT_HASHES['code_sha256']" in out and "remove it" in out
    with pytest.raises(SystemExit, match="not a LeRobot dataset"):
        compare.main(["--roots", str(tmp_path / "nothing"), str(recorded[0])])


def test_compare_recordings_records_a_commit_with_that_commits_code(
    recorded, tmp_path, monkeypatch, capsys, load_script
):
    """--commit exports the commit's tree and records with it ahead of the installed package."""
    compare = load_script("compare_recordings")
    if subprocess.run(["git", "-C", str(compare.REPO), "rev-parse", "HEAD"], capture_output=True).returncode:
        pytest.skip("not a git checkout")
    made = []

    def record(code, root, episodes, seed, flags):
        if code is not None:
            compare.check_imported_from(code)  # gym_forceps and lerobot_tairnn come from the exported tree
        made.append((code, episodes, seed, flags))
        shutil.copytree(recorded[0], root)

    monkeypatch.setattr(compare, "record", record)
    argv = ["--commit", "HEAD", "--episodes", "2", "--seed", str(SEED), "--output_dir", str(tmp_path)]
    assert compare.main([*argv, "--recorder_flag=--env.distractors=paper"]) == 0
    assert made == [
        (tmp_path / "code-old", 2, SEED, ["--env.distractors=paper"]),
        (None, 2, SEED, made[1][3]),
    ]
    assert (tmp_path / "code-old" / "envs" / "gym_forceps" / "hashes.py").is_file()
    assert "nothing to list" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="not a commit"):
        compare.main(["--commit", "no-such-revision", "--output_dir", str(tmp_path)])
    (tmp_path / "code-old" / "envs" / "gym_forceps").rename(tmp_path / "elsewhere")
    with pytest.raises(SystemExit, match="is not what Python imports"):  # the installed one would be
        compare.check_imported_from(tmp_path / "code-old")
