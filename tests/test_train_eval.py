"""End to end through LeRobot's own entry points: `lerobot-train` (with in-training sim eval), then
`lerobot-eval` and `from_pretrained` on the checkpoint it wrote."""

import json
import runpy
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from lerobot_tairnn.training_jobs import child_env

BIN = Path(sys.executable).parent


def run(cmd: list[str], timeout: int = 300) -> str:
    exe = shutil.which(cmd[0], path=str(BIN)) or cmd[0]
    proc = subprocess.run(
        [exe, *cmd[1:]], env=child_env(HF_HUB_OFFLINE="1"), capture_output=True, text=True, timeout=timeout
    )
    assert proc.returncode == 0, f"{' '.join(cmd)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}"
    return proc.stdout + proc.stderr


@pytest.fixture(scope="module", params=["sarnn", "tairnn"])
def trained(request, small_dataset, tmp_path_factory):
    repo_id, root = small_dataset
    out = tmp_path_factory.mktemp(request.param) / "train"
    log = run(
        [
            "lerobot-train",
            f"--policy.type={request.param}",
            f"--dataset.repo_id={repo_id}",
            f"--dataset.root={root}",
            "--policy.sequence_length=12",
            "--steps=4",
            "--batch_size=2",
            "--num_workers=0",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--wandb.enable=false",
            f"--output_dir={out}",
            "--save_freq=4",
            "--log_freq=2",
            "--env.type=forceps",
            "--env_eval_freq=4",
            "--eval.n_episodes=2",
            "--eval.batch_size=2",  # in LeRobot's default AsyncVectorEnv, one worker process per episode
            "--env.episode_length=25",
            # SARNN's run also keeps a weight average, so the stock loop's `update` hook and the rest of the
            # chain (checkpoint, lerobot-eval, from_pretrained) are exercised with one, and predicts the
            # pose 6 steps ahead, whose extra actions the stock dataset pads past each episode's end.
            *(
                ["--policy.ema_decay=0.5", "--policy.future_pose_horizon=6"]
                if request.param == "sarnn"
                else []
            ),
            # TAIRNN's run trains with LeRobot's own optimiser and scheduler flags instead of the preset's,
            # as the README shows for decoupled weight decay.
            *(
                [
                    "--use_policy_training_preset=false",
                    "--optimizer.type=adamw",
                    "--optimizer.weight_decay=0.1",
                    "--scheduler.type=cosine_annealing_with_warmup",
                    "--scheduler.num_warmup_steps=2",
                ]
                if request.param == "tairnn"
                else []
            ),
        ]
    )
    return request.param, out, log


def test_lerobot_train_writes_a_checkpoint_and_evaluates_in_sim(trained):
    name, out, log = trained
    checkpoint = out / "checkpoints" / "last" / "pretrained_model"
    for filename in ("config.json", "model.safetensors", "train_config.json", "policy_preprocessor.json"):
        assert (checkpoint / filename).is_file(), filename
    config = json.loads((checkpoint / "config.json").read_text())
    assert config["type"] == name
    if name == "tairnn":
        assert len(config["camera_pose"]) == 7  # read from the recorded dataset
        train_config = json.loads((checkpoint / "train_config.json").read_text())
        assert train_config["optimizer"]["type"] == "adamw"
        assert train_config["optimizer"]["weight_decay"] == 0.1
        assert train_config["scheduler"]["type"] == "cosine_annealing_with_warmup"
        # What the optimiser ran with, as lerobot-train saved it for a resume: AdamW's decoupled decay.
        training_state = out / "checkpoints" / "last" / "training_state"
        (group,) = json.loads((training_state / "optimizer_param_groups.json").read_text())
        assert group["decoupled_weight_decay"] and group["weight_decay"] == 0.1
    assert "pc_success" in log  # LeRobot's periodic rollout in the forceps env ran
    if name == "sarnn":  # lerobot-train moved the average after each of its 4 optimiser steps
        weights = load_file(checkpoint / "model.safetensors")
        assert int(weights["ema_updates"]) == 4
        assert not torch.equal(weights["ema_model.action_head.weight"], weights["model.action_head.weight"])
        assert "model.future_pose_head.weight" in weights and "future_pose_loss" in log
    assert any((out / "eval").rglob("*.mp4"))


def test_lerobot_eval_runs_the_checkpoint(trained, tmp_path):
    name, out, _ = trained
    checkpoint = out / "checkpoints" / "last" / "pretrained_model"
    run(
        [
            "lerobot-eval",
            f"--policy.path={checkpoint}",
            "--env.type=forceps",
            "--env.task=ForcepsApproach-v0",
            "--env.episode_length=25",
            "--eval.n_episodes=2",
            "--eval.batch_size=2",
            # In one process: the workers of LeRobot's default AsyncVectorEnv start from a forkserver that
            # imports lerobot-eval, torch and all, again (12 s here); lerobot-train's rollout above runs them.
            "--eval.use_async_envs=false",
            "--policy.device=cpu",
            f"--output_dir={tmp_path}",
        ]
    )
    info = json.loads((tmp_path / "eval_info.json").read_text())
    episodes = info["per_episode"] if "per_episode" in info else info["overall"]
    assert episodes  # the stock report exists
    assert 0.0 <= info["overall"]["pc_success"] <= 100.0


def test_from_pretrained_matches_a_fresh_load(trained):
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    import lerobot_tairnn  # noqa: F401

    _, out, _ = trained
    checkpoint = out / "checkpoints" / "last" / "pretrained_model"
    config = PreTrainedConfig.from_pretrained(checkpoint)
    policies = [get_policy_class(config.type).from_pretrained(checkpoint) for _ in range(2)]
    pre, post = make_pre_post_processors(config, pretrained_path=checkpoint)
    obs = {
        "observation.image": torch.rand(1, 3, 64, 64),
        "observation.state": torch.tensor([[0.0, 0.0, 0.05, 1, 0, 0, 0]]),
    }
    actions = [post(p.select_action(pre(dict(obs)))) for p in policies]
    assert torch.equal(actions[0], actions[1])
    assert actions[0].shape == (1, 7)


def run_query_script(script: str, trained, small_dataset, capsys, *args: str) -> str | None:
    """stdout of scripts/<script> on the trained checkpoint, or None once it has refused a SARNN one.

    Run as `python scripts/<script>` runs it, but in this process: a fresh one would spend most of the test
    importing torch and LeRobot again."""
    name, out, _ = trained
    _, root = small_dataset
    checkpoint = out / "checkpoints" / "last" / "pretrained_model"
    path = Path(__file__).parents[1] / "scripts" / script
    argv = [str(path), f"--policy.path={checkpoint}", f"--dataset.root={root}", *args]
    capsys.readouterr()
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(sys, "argv", argv)
        if name == "sarnn":
            with pytest.raises(SystemExit, match="only TAIRNN's queries read the state"):
                runpy.run_path(str(path), run_name="__main__")
            return None
        runpy.run_path(str(path), run_name="__main__")
    return capsys.readouterr().out


def test_query_spread_script_reads_a_tairnn_checkpoint(trained, small_dataset, capsys):
    stdout = run_query_script("tairnn_query_spread.py", trained, small_dataset, capsys, "--frames=20")
    if stdout is None:
        return
    rows = [line.split(":")[1].split() for line in stdout.splitlines() if "from the" in line]
    position_part, bias_part = ([float(v) for v in row] for row in rows)
    assert len(position_part) == len(bias_part) == 6
    # Four training steps leave the default initialisation's imbalance in place.
    assert max(position_part) < min(bias_part)


def test_query_gradients_script_trains_only_the_chosen_query_part(trained, small_dataset, capsys):
    stdout = run_query_script(
        "tairnn_query_gradients.py",
        trained,
        small_dataset,
        capsys,
        "--batch_size=2",
        "--train_batches=2",
        "--held_batches=1",
        "--steps=3",
        "--lr=0.05",
    )
    if stdout is None:
        return
    assert "consistency of pure noise: about 0.71" in stdout
    rows = {}
    for line in stdout.splitlines():
        for arm in ("checkpoint", "position weights", "query bias", "all parameters"):
            if line.strip().startswith(arm) and "|gradient|" not in line:
                rows[arm] = line.strip()[len(arm) :].split()
    assert set(rows) == {"checkpoint", "position weights", "query bias", "all parameters"}
    # Columns: 4 loss terms, position part range, bias part range (and the arm's time).
    losses = {arm: [float(v) for v in row[:4]] for arm, row in rows.items()}
    assert all(v == v and v >= 0 for row in losses.values() for v in row)
    position_part = {arm: row[4] for arm, row in rows.items()}
    bias_part = {arm: row[5] for arm, row in rows.items()}
    # Each query arm moves its own part of the logits and leaves the other one as the checkpoint had it.
    assert bias_part["position weights"] == bias_part["checkpoint"]
    assert position_part["position weights"] != position_part["checkpoint"]
    assert position_part["query bias"] == position_part["checkpoint"]


def test_a_constant_query_position_makes_tairnns_attention_blind_to_the_tool(trained, tmp_path):
    from lerobot.configs import PreTrainedConfig

    from lerobot_tairnn.evaluate import CheckpointError, load_policy

    name, out, _ = trained
    checkpoint = out / "checkpoints" / "last" / "pretrained_model"
    if name == "sarnn":
        with pytest.raises(CheckpointError, match="does not apply"):
            load_policy(str(checkpoint), overrides={"query_position": "constant"})
        return
    image = torch.rand(1, 3, 64, 64).expand(2, 3, 64, 64)
    states = torch.tensor([[0.02, -0.01, 0.04, 1, 0, 0, 0], [-0.02, 0.02, 0.06, 1, 0, 0, 0]])

    def maps(policy, pre):
        batch = pre({"observation.image": image, "observation.state": states})
        with torch.no_grad():
            return policy.model.attend(batch["observation.image"], batch["observation.state"])[1]

    before = set(Path(tempfile.gettempdir()).iterdir())
    policy, pre, _, _ = load_policy(str(checkpoint))
    assert set(Path(tempfile.gettempdir()).iterdir()) == before  # no tmp*.json of LeRobot's left behind
    seen = maps(policy, pre)
    assert not torch.equal(seen[0], seen[1])  # the paper's queries: two tool positions, two sets of maps
    policy, pre, _, cfg = load_policy(str(checkpoint), overrides={"query_position": "constant"})
    blind = maps(policy, pre)
    assert cfg.query_position == "constant" and torch.equal(blind[0], blind[1])
    # The stock lerobot-eval takes it as a flag on the saved config.
    assert (
        PreTrainedConfig.from_pretrained(
            checkpoint, cli_overrides=["--query_position=constant"]
        ).query_position
        == "constant"
    )
    run(
        [
            "lerobot-tairnn-eval",
            f"--policy.path={checkpoint}",
            "--policy.query_position=constant",
            "--env.steps=3",
            "--eval.trials_per_area=1",
            f"--output_dir={tmp_path}",
        ]
    )
    info = json.loads((tmp_path / "run_info.json").read_text())
    assert info["policy_overrides"] == {"query_position": "constant"}
    assert len(json.loads((tmp_path / "table1.json").read_text())["trials"]) == 5


@pytest.fixture(scope="module")
def small_dataset_tool_hidden(small_dataset, tmp_path_factory):
    """The small dataset recorded again with the tool left out of every frame: the same states and actions."""
    from lerobot_tairnn.record import main

    repo_id, _ = small_dataset
    root = tmp_path_factory.mktemp("datasets") / "small-tool-hidden"
    main(
        [
            f"--dataset.repo_id={repo_id}",
            f"--dataset.root={root}",
            "--dataset.num_episodes=3",
            "--seed=7",
            "--env.hide_tool_from_step=0",
        ]
    )
    return root


def test_open_loop_tool_effect_runs_a_checkpoint_along_both_recordings(
    trained, small_dataset, small_dataset_tool_hidden, load_script, capsys
):
    script = load_script("open_loop_tool_effect")
    _, out, _ = trained
    repo_id, root = small_dataset
    checkpoint = str(out / "checkpoints" / "last" / "pretrained_model")
    pair = ["--in_view", str(root), "--hidden", str(small_dataset_tool_hidden), f"--repo_id={repo_id}"]
    capsys.readouterr()
    script.main([checkpoint, *pair, "--steps=12"])
    rows = [
        line.split(" | ")
        for line in capsys.readouterr().out.splitlines()
        if line.startswith("| train |")  # the run's folder names the checkpoint
    ]
    assert [row[1] for row in rows] == ["0-11", "0-9", "10-11"]
    error_in_view, error_hidden = (float(v) for v in rows[0][2].split(" / "))
    change = float(rows[0][5])
    assert error_in_view > 0 and error_hidden > 0
    # the tool's pixels reach the action even after four training steps, and move the attention points
    assert 0 < change < 50 and float(rows[0][-1].rstrip(" |")) > 0
    with pytest.raises(SystemExit, match="recorded with the tool in view"):
        script.main([checkpoint, "--in_view", str(root), "--hidden", str(root), f"--repo_id={repo_id}"])
