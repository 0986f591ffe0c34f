"""SARNN and TAIRNN as LeRobot policies: gradients, recurrence, save/load, processors, bad input."""

import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature

from lerobot_tairnn import predictive_rnn
from lerobot_tairnn.augment import AugmentationConfig
from lerobot_tairnn.policies.sarnn import SARNNConfig, SARNNPolicy, make_sarnn_pre_post_processors
from lerobot_tairnn.policies.tairnn import TAIRNNConfig, TAIRNNPolicy, make_tairnn_pre_post_processors

CAMERA_POSE = [0.0, -0.13, 0.15, 0.358, -0.934, 0.0, 0.0]
STATS = {
    "observation.state": {"min": torch.full((7,), -0.1), "max": torch.full((7,), 0.1)},
    "action": {"min": torch.full((7,), -0.1), "max": torch.full((7,), 0.1)},
}
MODELS = {
    "sarnn": (SARNNConfig, SARNNPolicy, make_sarnn_pre_post_processors, {}),
    "tairnn": (TAIRNNConfig, TAIRNNPolicy, make_tairnn_pre_post_processors, {"camera_pose": CAMERA_POSE}),
}


def features(height=64, width=64, state_dim=7):
    inputs = {
        "observation.image": PolicyFeature(FeatureType.VISUAL, (3, height, width)),
        "observation.state": PolicyFeature(FeatureType.STATE, (state_dim,)),
    }
    return inputs, {"action": PolicyFeature(FeatureType.ACTION, (7,))}


def make(name, stats=STATS, **overrides):
    config_cls, policy_cls, _, extra = MODELS[name]
    inputs, outputs = features()
    config = config_cls(
        input_features=inputs,
        output_features=outputs,
        device="cpu",
        push_to_hub=False,
        **{**extra, **overrides},
    )
    return policy_cls(config, dataset_stats=stats)


def training_batch(policy, batch_size=3, leading_pad=(0, 5, 20)):
    steps = policy.config.sequence_length
    actions = len(policy.config.action_delta_indices)
    pad = torch.zeros(batch_size, steps + 1, dtype=torch.bool)
    for row, n in enumerate(leading_pad):
        pad[row, :n] = True
    action_pad = torch.zeros(batch_size, actions, dtype=torch.bool)
    action_pad[:, :steps] = pad[:, :steps]
    torch.manual_seed(0)
    return {
        "observation.image": torch.rand(batch_size, steps + 1, 3, 64, 64),
        "observation.state": torch.rand(batch_size, steps + 1, 7) * 2 - 1,
        "action": torch.rand(batch_size, actions, 7) * 2 - 1,
        "observation.image_is_pad": pad,
        "observation.state_is_pad": pad.clone(),
        "action_is_pad": action_pad,
    }


def step_batch(batch_size=2, seed=0):
    generator = torch.Generator().manual_seed(seed)
    return {
        "observation.image": torch.rand(batch_size, 3, 64, 64, generator=generator),
        "observation.state": torch.rand(batch_size, 7, generator=generator) * 2 - 1,
    }


@pytest.mark.parametrize(
    "name, overrides",
    [
        ("sarnn", {}),
        ("tairnn", {}),
        ("tairnn", {"point_temperature": 0.01}),
        ("tairnn", {"point_temperature": 0.01, "point_temperature_warmup_steps": 10}),
        ("sarnn", {"residual_action": True}),
        ("tairnn", {"ema_decay": 0.9}),
        ("sarnn", {"image_loss_frame_fraction": 0.25}),
        ("tairnn", {"lstm_tool_image_point": True}),
        ("tairnn", {"point_temperature": 0.01, "attention_spread_weight": 1.0}),
        ("sarnn", {"future_pose_horizon": 5}),
        ("tairnn", {"future_pose_horizon": 5}),
    ],
)
def test_every_parameter_gets_a_gradient(name, overrides):
    policy = make(name, sequence_length=8, attention_loss_warmup_steps=0, **overrides)
    policy.train()
    loss, info = policy.forward(training_batch(policy))
    loss.backward()
    extra = {"spread_loss"} if overrides.get("attention_spread_weight") else set()
    extra |= {"future_pose_loss"} if overrides.get("future_pose_horizon") else set()
    assert set(info) == {"state_loss", "image_loss", "attention_loss"} | extra
    trained = list(policy.get_optim_params())
    missing = [n for n, p in policy.model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not missing, missing
    assert len(trained) == len(list(policy.model.parameters()))
    if policy.ema_model is not None:  # the average is not trained, only moved by `update`
        assert all(p.grad is None for p in policy.ema_model.parameters())
        assert not {id(p) for p in policy.ema_model.parameters()} & {id(p) for p in trained}


def test_tairnn_training_points_reach_the_soft_argmax_over_the_warmup_steps():
    policy = make("tairnn", sequence_length=4, point_temperature=0.01, point_temperature_warmup_steps=4)
    policy.train()
    batch = training_batch(policy)
    weights = []
    for _ in range(6):
        policy.forward(batch)
        weights.append(policy.model.attention.sharp_point_weight)
    assert weights == [0.0, 0.15625, 0.5, 0.84375, 1.0, 1.0]  # the S-curve of the attention-loss warm-up


@pytest.mark.parametrize("name", MODELS)
def test_under_bf16_autocast_the_points_and_recurrence_stay_float32_and_near_the_fp32_ones(name):
    # What `--policy.use_amp=true` does on a CPU: lerobot-train and lerobot-eval run the policy in autocast.
    torch.manual_seed(0)
    policy = make(name, sequence_length=8, attention_loss_warmup_steps=0)
    policy.train()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        loss, _ = policy.forward(training_batch(policy))
    loss.backward()
    assert torch.isfinite(loss)
    assert all(p.grad is not None and p.grad.dtype == torch.float32 for p in policy.parameters())

    policy.eval()
    batch = step_batch()
    actions, points = {}, {}
    for amp in (False, True):
        policy.reset()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):
            actions[amp] = torch.cat([policy.select_action(batch) for _ in range(3)])
        points[amp] = policy.last_attention["points"]
    assert actions[True].dtype == points[True].dtype == policy.last_attention["maps"].dtype == torch.float32
    # Only the convolutions ran in bfloat16 (8 mantissa bits): a point moves by less than a map cell (the
    # temperature-0.01 soft-argmax of SARNN's random-init features moved them up to half a cell over 12 seeds).
    assert (points[True] - points[False]).abs().max() < 1.0 / policy.config.feature_map_shape[0]
    assert (actions[True] - actions[False]).abs().max() < 0.05


@pytest.mark.parametrize("name", MODELS)
def test_detached_attention_targets_change_only_the_generators_gradient(name):
    grads = {}
    for detach in (False, True):
        torch.manual_seed(0)
        policy = make(
            name,
            sequence_length=8,
            attention_loss_warmup_steps=0,
            detach_attention_targets=detach,
            augmentation=AugmentationConfig(enable=False),
        )
        policy.model.loss(*loss_inputs(policy))["attention_loss"].backward()
        grads[detach] = {n: p.grad.clone() for n, p in policy.named_parameters() if p.grad is not None}
    assert torch.allclose(grads[False]["model.point_head.weight"], grads[True]["model.point_head.weight"])
    generator = [n for n in grads[False] if n.startswith("model.attention.")]
    assert generator and any(not torch.allclose(grads[False][n], grads[True][n]) for n in generator)


@pytest.mark.parametrize("in_attention", [True, False])
def test_state_noise_reaches_the_attention_only_when_asked(in_attention):
    policy = make(
        "tairnn",
        sequence_length=8,
        augmentation=AugmentationConfig(state_noise_std=0.5, state_noise_in_attention=in_attention),
    )
    seen = {}
    attend = policy.model.attend

    def recording_attend(frames, states):
        seen.setdefault("attention", []).append(states.clone())
        return attend(frames, states)

    step = policy.model.step

    def recording_step(points, states, hidden):
        seen.setdefault("lstm", []).append(states.clone())
        return step(points, states, hidden)

    policy.model.attend, policy.model.step = recording_attend, recording_step
    inputs = loss_inputs(policy)
    policy.model.loss(*inputs)
    states = inputs[1][:, :-1]
    measured = states[inputs[3][:, :-1]]
    attention_states = torch.cat(seen["attention"])
    assert torch.equal(attention_states, measured) is not in_attention
    # The LSTM's state input is noisy either way.
    assert not torch.allclose(torch.stack(seen["lstm"], dim=1), states[:, -len(seen["lstm"]) :])


@pytest.mark.parametrize("name", MODELS)
def test_point_noise_reaches_the_lstm_and_not_the_attention_targets(name, monkeypatch):
    # No other augmentation, so the generator's points are the same in both runs.
    monkeypatch.setattr(predictive_rnn, "augment_images", lambda frames, config: frames)
    clean = AugmentationConfig(state_noise_std=0.0)
    policy = make(name, sequence_length=8, attention_loss_warmup_steps=0, augmentation=clean)
    seen = {}
    attend, step = policy.model.attend, policy.model.step

    def recording_attend(frames, states):
        points, maps = attend(frames, states)
        seen.setdefault("generated", []).append(points.detach().clone())
        return points, maps

    def recording_step(points, states, hidden):
        seen.setdefault("lstm", []).append(points.detach().clone())
        return step(points, states, hidden)

    policy.model.attend, policy.model.step = recording_attend, recording_step
    inputs = loss_inputs(policy)
    torch.manual_seed(0)
    quiet = policy.model.loss(*inputs)
    quiet_lstm = torch.stack(seen.pop("lstm"), dim=1)
    policy.config.augmentation.point_noise_std = 0.05
    torch.manual_seed(0)
    noisy = policy.model.loss(*inputs)
    noisy_lstm = torch.stack(seen.pop("lstm"), dim=1)
    assert torch.allclose(seen["generated"][0], seen["generated"][1])
    assert 0.02 < (noisy_lstm - quiet_lstm).std() < 0.08
    # The point head's targets are the clean points: only what the LSTM read (and so predicted) moved.
    assert not torch.isclose(noisy["attention_loss"], quiet["attention_loss"])
    with pytest.raises(ValueError, match="point_noise_std"):
        AugmentationConfig(point_noise_std=-0.1)


def loss_inputs(policy, batch=None):
    """`PredictiveRNN.loss` arguments for a training batch, attention weight 1."""
    batch = training_batch(policy) if batch is None else batch
    frame_valid = ~batch["observation.image_is_pad"]
    return (
        batch["observation.image"],
        batch["observation.state"],
        batch["action"],
        frame_valid,
        ~batch["action_is_pad"],
        1.0,
        policy.action_base(batch["observation.state"][:, :-1]),
    )


@pytest.mark.parametrize("name", MODELS)
def test_padding_before_the_episode_start_is_a_zero_state(name):
    """A window padded at the front trains exactly like the same frames presented from a zero state."""
    policy = make(name, sequence_length=8, augmentation=AugmentationConfig(enable=False))
    policy.eval()
    batch = training_batch(policy, batch_size=1, leading_pad=(3,))
    padded_loss, _ = policy.forward(batch)
    # The same 6 real frames (5 inputs + the next-frame target) without padding.
    trimmed = {k: v[:, 3:] for k, v in batch.items()}
    policy.config.sequence_length = 5
    trimmed_loss, _ = policy.forward(trimmed)
    assert torch.allclose(padded_loss, trimmed_loss, atol=1e-6)


@pytest.mark.parametrize("name", MODELS)
def test_future_pose_target_is_the_action_a_horizon_ahead_and_skips_padding(name):
    horizon, steps = 4, 6
    policy = make(
        name,
        sequence_length=steps,
        future_pose_horizon=horizon,
        augmentation=AugmentationConfig(enable=False),
    ).eval()
    # The window's own actions, then horizon - 1 more from the delta indices (no image loaded for them).
    assert policy.config.action_delta_indices == list(range(1 - steps, horizon))
    batch = training_batch(policy, batch_size=2, leading_pad=(0, 2))
    with torch.no_grad():
        _, info = policy.forward(batch)
        hidden, outputs = None, []
        for t in range(steps):  # the recurrence by hand, row 0 (no padding)
            points, _ = policy.model.attend(
                batch["observation.image"][:1, t], batch["observation.state"][:1, t]
            )
            _, hidden = policy.model.act(points, batch["observation.state"][:1, t], hidden)
            outputs.append(policy.model.future_pose(hidden[0]))
    predicted = torch.cat(outputs)
    # Row 0 alone: its target for input t is action t + horizon - 1.
    row0 = policy.forward({k: v[:1] for k, v in batch.items()})[1]["future_pose_loss"]
    expected = torch.nn.functional.mse_loss(predicted, batch["action"][0, horizon - 1 : horizon - 1 + steps])
    assert row0 == pytest.approx(float(expected), rel=1e-4)
    # Targets past the episode's end are padding: changing them changes nothing; the real ones count.
    padded = {k: v.clone() for k, v in batch.items()}
    padded["action_is_pad"][:, -2:] = True
    changed = {k: v.clone() for k, v in padded.items()}
    changed["action"][:, -2:] += 5.0
    assert policy.forward(changed)[1]["future_pose_loss"] == policy.forward(padded)[1]["future_pose_loss"]
    real = {k: v.clone() for k, v in batch.items()}
    real["action"][:, -1] += 5.0
    assert policy.forward(real)[1]["future_pose_loss"] > info["future_pose_loss"] + 1.0
    assert policy.forward(real)[1]["state_loss"] == info["state_loss"]
    # Acting never needs the head: the action is that of the same policy without it.
    plain = make(name, sequence_length=steps).eval()
    plain.model.load_state_dict(policy.model.state_dict(), strict=False)
    obs = step_batch()
    assert torch.equal(plain.select_action(obs), policy.select_action(obs))


def test_future_pose_horizon_is_checked():
    with pytest.raises(ValueError, match="future_pose_horizon must be 0"):
        make("sarnn", future_pose_horizon=1)
    policy = make("sarnn", sequence_length=4, future_pose_horizon=3)
    batch = training_batch(policy, batch_size=1, leading_pad=(0,))
    batch["action"], batch["action_is_pad"] = batch["action"][:, :4], batch["action_is_pad"][:, :4]
    with pytest.raises(ValueError, match="future_pose_horizon - 1 = 2 more"):
        policy.forward(batch)


@pytest.mark.parametrize("name", MODELS)
def test_select_action_carries_the_state_per_env_and_reset_clears_it(name):
    policy = make(name).eval()
    obs = step_batch(batch_size=2)
    first = policy.select_action(obs)
    second = policy.select_action(obs)
    assert first.shape == (2, 7)
    assert not torch.allclose(first, second)  # the LSTM state moved on
    policy.reset()
    assert torch.allclose(policy.select_action(obs), first)
    # Each env's action depends on its own history only.
    policy.reset()
    single = policy.select_action({k: v[:1] for k, v in obs.items()})
    assert torch.allclose(single, first[:1], atol=1e-6)


@pytest.mark.parametrize("name", MODELS)
def test_the_action_step_is_the_training_step_without_the_point_head(name):
    model = make(name).model
    points, state = torch.rand(2, 6, 2), torch.rand(2, 7) * 2 - 1
    hidden = (torch.randn(2, model.config.hidden_dim), torch.randn(2, model.config.hidden_dim))
    action, _, (h, c) = model.step(points, state, hidden)
    act_action, (act_h, act_c) = model.act(points, state, hidden)
    assert torch.equal(act_action, action) and torch.equal(act_h, h) and torch.equal(act_c, c)


@pytest.mark.parametrize("name", MODELS)
def test_attention_is_inspectable(name):
    policy = make(name).eval()
    policy.select_action(step_batch(batch_size=2))
    points, maps = policy.last_attention["points"], policy.last_attention["maps"]
    assert points.shape == (2, 6, 2)
    assert maps.shape == (2, 6, 14, 14)
    assert torch.allclose(maps.sum(dim=(-1, -2)), torch.ones(2, 6), atol=1e-5)
    assert ((points >= 0) & (points <= 1)).all()


def test_tool_image_point_is_the_tool_tip_projected_by_the_camera_pose():
    policy = make("tairnn", lstm_tool_image_point=True).eval()
    model = policy.model
    # Points on the optical axis project to the image centre; the camera sits at (0, -0.13, 0.15) looking
    # down and forward, its x axis along the base x axis.
    axis = model.attention.camera_transform.camera_from_base_rotation[2]
    on_axis = torch.tensor(CAMERA_POSE[:3]) + 0.12 * axis
    right = on_axis + torch.tensor([0.012, 0.0, 0.0])
    state = torch.zeros(2, 7)
    state[:, :3] = torch.stack((on_axis, right))
    point = model.tool_image_point(model.state_scaler.to_normalized(state))
    assert torch.allclose(point, torch.tensor([[0.0, 0.0], [0.1, 0.0]]), atol=1e-5)
    # The LSTM reads it as two inputs after the points and the state.
    assert model.core.input_size == 2 * 6 + 7 + 2
    points, normalized = torch.full((2, 6, 2), 0.5), model.state_scaler.to_normalized(state)
    action, _ = model.act(points, normalized, None)
    with torch.no_grad():
        model.core.weight_ih[:, -2:] = 0
    blind, _ = model.act(points, normalized, None)
    assert not torch.allclose(action, blind)


def test_tool_image_point_needs_tairnns_camera_pose():
    with pytest.raises(ValueError, match="lstm_tool_image_point.*camera pose"):
        make("sarnn", lstm_tool_image_point=True)


def make_residual(name, **overrides):
    """A residual-action policy whose action stats differ from the state's, so the base needs converting."""
    stats = {**STATS, "action": {"min": torch.full((7,), -0.2), "max": torch.full((7,), 0.05)}}
    return make(name, stats=stats, residual_action=True, **overrides)


@pytest.mark.parametrize("name", MODELS)
def test_residual_action_starts_by_holding_the_measured_pose(name):
    policy = make_residual(name).eval()
    obs = step_batch(batch_size=2)
    action = policy.select_action(obs)
    held = policy.model.state_scaler.to_raw(obs["observation.state"])
    assert torch.allclose(policy.action_scaler.to_raw(action), held, atol=1e-6)


@pytest.mark.parametrize("name", MODELS)
def test_residual_action_adds_the_step_to_the_state_before_noise(name):
    policy = make_residual(name, sequence_length=8)
    with torch.no_grad():
        policy.model.action_head.bias.fill_(0.01)
    batch = training_batch(policy)
    batch["action"] = policy.action_base(batch["observation.state"][:, :-1]) + 0.01
    # Noise on the LSTM's input would enter the loss if the step were added to the noisy state.
    noisy = policy.model.loss(*loss_inputs(policy, batch))
    assert noisy["state_loss"] < 1e-10
    # Off, the same head predicts the absolute pose 0.01 and misses the target.
    policy.config.residual_action = False
    assert policy.model.loss(*loss_inputs(policy, batch))["state_loss"] > 1e-3


def test_residual_action_needs_matching_state_and_action_widths():
    inputs, outputs = features(state_dim=3)
    with pytest.raises(ValueError, match="residual_action"):
        SARNNPolicy(
            SARNNConfig(input_features=inputs, output_features=outputs, device="cpu", residual_action=True)
        )


@pytest.mark.parametrize("name", MODELS)
def test_weight_average_trails_the_trained_weights_and_acts_outside_training(name):
    policy = make(name, sequence_length=6, ema_decay=0.5).train()
    optimizer = torch.optim.SGD(policy.get_optim_params(), lr=0.1)
    expected = {k: v.clone() for k, v in policy.model.state_dict().items()}
    for t in range(3):
        loss, _ = policy.forward(training_batch(policy))
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
        policy.update()  # what lerobot-train calls after each optimiser step
        decay = min(0.5, (1 + t) / (10 + t))  # the warm-up: 0.1, 0.18, 0.25
        expected = {k: decay * expected[k] + (1 - decay) * v for k, v in policy.model.state_dict().items()}
    averaged = policy.ema_model.state_dict()
    assert all(torch.allclose(averaged[k], v, atol=1e-6) for k, v in expected.items())
    assert not torch.allclose(averaged["action_head.weight"], policy.model.action_head.weight)
    # Outside training the average acts: the same actions as a policy whose weights are the average.
    policy.eval()
    plain = make(name).eval()
    plain.model.load_state_dict(averaged)
    obs = step_batch(batch_size=2)
    action = policy.select_action(obs)
    assert torch.equal(action, plain.select_action(obs))
    # Folding the average in (what evaluation does on loading) keeps those actions.
    policy.use_averaged_weights()
    policy.reset()
    assert policy.ema_model is None and torch.equal(policy.select_action(obs), action)


def test_weight_average_survives_a_save_and_load(tmp_path):
    policy = make("sarnn", sequence_length=6, ema_decay=0.9).train()
    with torch.no_grad():
        policy.model.action_head.bias.add_(0.5)
    policy.update()
    policy.save_pretrained(tmp_path)
    loaded = SARNNPolicy.from_pretrained(tmp_path)
    assert int(loaded.ema_updates) == 1
    for original, reloaded in ((policy.model, loaded.model), (policy.ema_model, loaded.ema_model)):
        saved = reloaded.state_dict()
        assert all(torch.equal(v, saved[k]) for k, v in original.state_dict().items())
    obs = step_batch(batch_size=2)
    assert torch.equal(policy.eval().select_action(obs), loaded.eval().select_action(obs))


def test_weight_average_decay_must_be_below_one():
    with pytest.raises(ValueError, match="ema_decay must be in"):
        make("sarnn", ema_decay=1.0)


@pytest.mark.parametrize("name", MODELS)
def test_image_loss_on_a_frame_subset_rebuilds_fewer_frames_and_estimates_the_full_loss(name):
    no_augmentation = AugmentationConfig(enable=False)
    full = make(name, sequence_length=8, augmentation=no_augmentation)
    subset = make(name, sequence_length=8, augmentation=no_augmentation, image_loss_frame_fraction=0.25)
    subset.model.load_state_dict(full.model.state_dict())
    rebuilt = []
    subset.model.decoder.register_forward_hook(lambda module, args, out: rebuilt.append(len(out)))
    inputs = loss_inputs(full)
    frames = int((inputs[3][:, :-1] & inputs[3][:, 1:]).sum())  # frames with a next frame: 8 + 3 + 0
    with torch.no_grad():
        target = float(full.train().model.loss(*inputs)["image_loss"])
        # Outside training every frame is rebuilt: the same loss as without the option.
        assert float(subset.eval().model.loss(*inputs)["image_loss"]) == pytest.approx(target, rel=1e-6)
        assert rebuilt == [frames]
        subset.train()
        torch.manual_seed(0)
        draws = [float(subset.model.loss(*inputs)["image_loss"]) for _ in range(60)]
    assert set(rebuilt[1:]) == {round(0.25 * frames)}
    assert len(set(draws)) > 1  # a fresh subset every step
    # Unbiased: the mean over draws approaches the loss over every frame.
    assert sum(draws) / len(draws) == pytest.approx(target, rel=0.02)


def test_spread_shortfall_of_known_points():
    # Point 0 sits still; point 1 jumps between x = 0 and x = 1 (SD 0.5, above any sensible floor).
    points = torch.zeros(4, 2, 2)
    points[:, 0] = torch.tensor([0.3, 0.6])
    points[1::2, 1, 0] = 1.0
    assert float(predictive_rnn.spread_shortfall(points, 0.05)) == pytest.approx(0.05 / 2, abs=1e-3)
    points[1::2, 0, 1] += 0.02  # y moves by +-0.01: SD 0.01
    assert float(predictive_rnn.spread_shortfall(points, 0.05)) == pytest.approx(0.04 / 2, abs=1e-3)
    assert float(predictive_rnn.spread_shortfall(points[:1], 0.05)) == 0.0  # one frame has no spread
    # Measured on the points, pushed through other points (the maps' centroids behind a saturated soft-argmax).
    centroids = torch.rand(4, 2, 2, requires_grad=True)
    shortfall = predictive_rnn.spread_shortfall(points, 0.05, centroids)
    assert shortfall.item() == pytest.approx(0.04 / 2, abs=1e-3)
    shortfall.backward()
    assert centroids.grad[:, 0].abs().sum() > 0 and not centroids.grad[:, 1].any()  # only the still point


@pytest.mark.parametrize("name", MODELS)
def test_spread_penalty_moves_still_points_and_is_off_by_default(name):
    inputs = None
    for weight in (0.0, 1.0):
        torch.manual_seed(0)
        # SARNN's default temperature saturates the spatial softmax of random-init features, which leaves its
        # points a gradient too faint for a short test; a warmer one keeps the same penalty and a usable push.
        overrides = {"point_temperature": 0.01} if name == "tairnn" else {"spatial_softmax_temperature": 1.0}
        # A floor above the random-init spread of both models, so every point starts penalised.
        policy = make(
            name,
            sequence_length=8,
            augmentation=AugmentationConfig(enable=False),
            attention_spread_weight=weight,
            attention_spread_floor=0.5,
            **overrides,
        )
        inputs = inputs or loss_inputs(policy)
        with torch.no_grad():
            losses = policy.model.loss(*inputs)
        if weight == 0.0:
            assert "spread_loss" not in losses
            baseline = float(losses["loss"])
            continue
        total = losses["state_loss"] + 0.1 * losses["image_loss"] + losses["attention_loss"] * inputs[5]
        assert float(losses["loss"] - total) == pytest.approx(float(losses["spread_loss"]), rel=1e-4)
        assert float(total) == pytest.approx(baseline, rel=1e-5)  # the same model otherwise
    # Trained on the penalty alone, the generator spreads its points (the map centroids) over the frames.
    optimizer = torch.optim.Adam(policy.model.attention.parameters(), lr=1e-2)
    before = float(losses["spread_loss"])
    for _ in range(50):
        optimizer.zero_grad()
        policy.model.loss(*inputs)["spread_loss"].backward()
        optimizer.step()
    with torch.no_grad():
        after = float(policy.model.loss(*inputs)["spread_loss"])
    assert after < 0.5 * before


def test_spread_penalty_weight_and_floor_are_checked():
    for bad in ({"attention_spread_weight": -1.0}, {"attention_spread_floor": 0.0}):
        with pytest.raises(ValueError, match="attention_spread_weight must be 0 or more"):
            make("sarnn", **bad)


def test_image_loss_frame_fraction_must_be_a_share():
    for bad in (0.0, 1.5):
        with pytest.raises(ValueError, match="image_loss_frame_fraction must be in"):
            make("sarnn", image_loss_frame_fraction=bad)


def test_input_mixing_blends_the_previous_prediction():
    policy = make("sarnn", input_mixing_ratio=0.5).eval()
    obs = step_batch(batch_size=1)
    policy.select_action(obs)
    assert policy._previous_state_prediction is not None
    pure = make("sarnn").eval()
    pure.load_state_dict(policy.state_dict())
    pure.select_action(obs)
    assert not torch.allclose(policy.select_action(obs), pure.select_action(obs))


@pytest.mark.parametrize("name", MODELS)
def test_save_and_load_give_identical_actions(name, tmp_path):
    policy = make(name).eval()
    policy.save_pretrained(tmp_path)
    loaded = type(policy).from_pretrained(tmp_path)
    obs = step_batch(batch_size=2, seed=3)
    for _ in range(3):
        assert torch.equal(policy.select_action(obs), loaded.select_action(obs))
    if name == "tairnn":
        assert loaded.config.camera_pose == pytest.approx(CAMERA_POSE)


@pytest.mark.parametrize("name", MODELS)
def test_processors_normalise_with_the_dataset_stats(name):
    _, _, make_processors, _ = MODELS[name]
    policy = make(name)
    pre, post = make_processors(policy.config, dataset_stats=STATS)
    out = pre({"observation.image": torch.rand(3, 64, 64), "observation.state": torch.full((7,), 0.05)})
    assert out["observation.state"].shape == (1, 7)
    assert torch.allclose(out["observation.state"], torch.full((1, 7), 0.5))
    assert torch.allclose(post(torch.zeros(1, 7)), torch.zeros(1, 7))


def test_query_position_weights_get_their_own_learning_rate():
    policy = make("tairnn", optimizer_lr_query_position=0.02, sequence_length=6, scheduler_warmup_steps=10)
    config = policy.config
    ratio = 0.02 / config.optimizer_lr
    optimizer = config.get_optimizer_preset().build(policy.get_optim_params())
    scheduler = config.get_scheduler_preset().build(optimizer, num_training_steps=100)
    scheduler.step()  # out of the warm-up's first step, whose learning rates are 0
    attention = policy.model.attention
    before = {name: p.detach().clone() for name, p in policy.named_parameters()}
    loss, _ = policy.forward(training_batch(policy, leading_pad=(0, 0, 2)))
    loss.backward()
    optimizer.step()
    # Adam's first step moves every weight with a gradient by about its group's learning rate (less where the
    # gradient is not far above Adam's eps; float32 rounds the bias, of order 10, to about 1 %).
    moved = {name: (p.detach() - before[name]).abs().max().item() for name, p in policy.named_parameters()}
    lr = optimizer.param_groups[0]["lr"]
    assert lr > 0
    assert moved["model.attention.query_bias"] == pytest.approx(lr, rel=0.05)
    assert moved["model.attention.query_weight"] == pytest.approx(ratio * lr, rel=0.05)
    assert sum(p is attention.query_weight for g in optimizer.param_groups for p in g["params"]) == 1
    with pytest.raises(ValueError, match="optimizer_lr_query_position must be positive"):
        make("tairnn", optimizer_lr_query_position=0.0)


def test_missing_camera_pose_names_the_fix():
    with pytest.raises(ValueError, match="--policy.camera_pose"):
        make("tairnn", camera_pose=None)


def test_malformed_camera_pose_quaternion_is_rejected():
    with pytest.raises(ValueError, match="zero quaternion"):
        make("tairnn", camera_pose=[0, 0, 0.5, 0, 0, 0, 0])


def test_point_temperature_warmup_without_a_point_temperature_names_the_fix():
    with pytest.raises(ValueError, match="needs --policy.point_temperature"):
        make("tairnn", point_temperature_warmup_steps=100)


def test_unknown_encoder_padding_mode_is_rejected():
    with pytest.raises(ValueError, match="encoder_padding_mode"):
        make("sarnn", encoder_padding_mode="circularish")


@pytest.mark.parametrize("name", MODELS)
def test_image_size_the_encoder_cannot_fit(name):
    config_cls, policy_cls, _, extra = MODELS[name]
    inputs, outputs = features(height=63, width=63)
    config = config_cls(input_features=inputs, output_features=outputs, device="cpu", **extra)
    with pytest.raises(ValueError, match="observation.image' height 63"):
        policy_cls(config, dataset_stats=STATS)


def test_missing_image_feature_names_it():
    inputs, outputs = features()
    del inputs["observation.image"]
    config = SARNNConfig(input_features=inputs, output_features=outputs, device="cpu")
    with pytest.raises(ValueError, match="camera image feature"):
        SARNNPolicy(config, dataset_stats=STATS)


def test_missing_state_feature_names_it():
    inputs, outputs = features()
    del inputs["observation.state"]
    config = SARNNConfig(input_features=inputs, output_features=outputs, device="cpu")
    with pytest.raises(ValueError, match="observation.state"):
        SARNNPolicy(config, dataset_stats=STATS)


@pytest.mark.parametrize("name", MODELS)
def test_bad_batches_are_named(name):
    policy = make(name).eval()
    with pytest.raises(ValueError, match="observation.image' has shape"):
        policy.select_action(
            {"observation.image": torch.rand(1, 3, 32, 32), "observation.state": torch.zeros(1, 7)}
        )
    with pytest.raises(ValueError, match="width 6"):
        policy.select_action(
            {"observation.image": torch.rand(1, 3, 64, 64), "observation.state": torch.zeros(1, 6)}
        )
    nan_state = torch.zeros(1, 7)
    nan_state[0, 2] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        policy.select_action({"observation.image": torch.rand(1, 3, 64, 64), "observation.state": nan_state})
    batch = training_batch(policy)
    batch["action"][0, 0, 0] = float("inf")
    with pytest.raises(ValueError, match="'action' contains NaN or inf"):
        policy.forward(batch)


@pytest.mark.parametrize("name", MODELS)
def test_model_card_names_the_policy_and_its_paper(name, monkeypatch):
    # LeRobot validates the card's YAML against the Hub's API; tests are offline.
    monkeypatch.setattr("huggingface_hub.repocard.RepoCard.validate", lambda self, *args, **kwargs: None)
    card = make(name).generate_model_card("local/forceps15", name, None, None)
    assert f"## {name.upper()}" in card.text
    assert "lerobot" in card.content


@pytest.mark.parametrize("native_bf16", [False, True])
def test_use_amp_turns_itself_off_with_a_warning_on_a_cpu_without_bfloat16_instructions(
    native_bf16, monkeypatch, caplog
):
    for check in ("_is_avx512_bf16_supported", "_is_amx_tile_supported"):
        monkeypatch.setattr(torch.cpu, check, lambda: native_bf16, raising=False)
    inputs, outputs = features()
    with caplog.at_level("WARNING"):
        config = SARNNConfig(input_features=inputs, output_features=outputs, device="cpu", use_amp=True)
    assert config.use_amp is native_bf16
    assert ("deactivating AMP" in caplog.text) is not native_bf16
