"""Does TAIRNN's training loss ask its queries to depend on where the tool is?

`tairnn_query_spread.py` shows that a trained TAIRNN's attention logits barely depend on the end-effector
position. This script asks why, on the checkpoint's own training objective (the policy's `forward`, on
windows of its dataset built from the policy's delta indices, as `lerobot-train` builds them):

1. The gradient signal. Over training batches (augmented, as in training) it prints the gradient norms of the
   loss with respect to the k query layers' position weights and their bias, each scaled by how much a unit
   change moves the queries (the position's SD over the batch for the weights, 1 for the bias), and their
   consistency over batches (|mean of the gradients| / mean of |gradient|: near 1 is a steady push, near
   1/sqrt(batches) is noise).
2. What the loss would gain. From the checkpoint it trains only the position weights, only the query bias,
   or every parameter (the control: how much more training helps anyway) for the same steps on the same
   batches, and prints each arm's loss terms on other windows of the dataset (drawn with the next seed, no
   augmentation; the checkpoint itself was trained on every window) and the logits' position / bias parts
   afterwards.

    python scripts/tairnn_query_gradients.py --policy.path=outputs/demo/train/tairnn/checkpoints/last/pretrained_model \
        --dataset.root=outputs/demo/data

About 4-5 min on a 2-core CPU with the defaults (150 steps per arm).
"""

import argparse
import copy
import time

import torch
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

from lerobot_tairnn.evaluate import load_policy

LOSS_TERMS = ("loss", "state_loss", "image_loss", "attention_loss")


def draw_batches(dataset, preprocessor, count: int, batch_size: int, seed: int) -> list[dict]:
    loader = torch.utils.data.DataLoader(
        dataset,
        batch_size=batch_size,
        shuffle=True,
        generator=torch.Generator().manual_seed(seed),
        drop_last=True,
    )
    batches = []
    for batch in loader:
        batches.append(preprocessor(batch))
        if len(batches) == count:
            return batches
    raise SystemExit(f"The dataset gives only {len(batches)} batches of {batch_size}; ask for fewer.")


def losses(policy, batches: list[dict]) -> dict[str, float]:
    """Mean loss terms over batches, without augmentation and without advancing the policy's schedules."""
    augmentation = policy.config.augmentation.enable
    policy.config.augmentation.enable = False
    policy.eval()
    totals = dict.fromkeys(LOSS_TERMS, 0.0)
    with torch.no_grad():
        for batch in batches:
            loss, terms = policy.forward(batch)
            totals["loss"] += float(loss)
            for key in LOSS_TERMS[1:]:
                totals[key] += terms[key]
    policy.config.augmentation.enable = augmentation
    return {key: value / len(batches) for key, value in totals.items()}


def logit_parts(policy, batches: list[dict]) -> tuple[torch.Tensor, torch.Tensor]:
    image_key = policy.config.image_key
    images = torch.cat([b[image_key][:, :-1].flatten(0, 1) for b in batches])[::16]
    states = torch.cat([b["observation.state"][:, :-1].flatten(0, 1) for b in batches])[::16]
    with torch.no_grad():
        position = policy.model.end_effector_position(states)
        return policy.model.attention.logit_spread(images, position)


def gradient_signal(policy, batches: list[dict]) -> None:
    attention = policy.model.attention
    policy.train()
    weight_grads, bias_grads, position_sd = [], [], []
    steps = int(policy.optimizer_steps)
    for batch in batches:
        policy.zero_grad(set_to_none=True)
        loss, _ = policy.forward(batch)
        loss.backward()
        weight_grads.append(attention.query_weight.grad.clone())
        bias_grads.append(attention.query_bias.grad.clone())
        with torch.no_grad():
            position = policy.model.end_effector_position(batch["observation.state"])
            camera = (
                attention.camera_transform(position) - attention.position_center_camera
            ) / attention.position_scale_m
            position_sd.append(camera.flatten(0, 1).std(0))
    policy.optimizer_steps.fill_(steps)
    policy.zero_grad(set_to_none=True)
    sd = torch.stack(position_sd).mean(0)  # (3,) per camera axis
    weight = torch.stack(weight_grads) * sd  # a unit weight change moves the query by the position's SD
    bias = torch.stack(bias_grads)
    print(
        f"Gradient signal over {len(batches)} augmented training batches (position SD per camera axis "
        f"{' '.join(f'{v:.2f}' for v in sd.tolist())}, in units of position_scale_m):"
    )
    print("  point            " + " ".join(f"{i:>9d}" for i in range(bias.shape[1])))
    for name, grads in (("position weights", weight), ("query bias", bias)):
        per_point = grads.flatten(2).norm(dim=-1)  # (batches, k)
        mean_norm = grads.mean(0).flatten(1).norm(dim=-1)
        print(f"  {name:16s} " + " ".join(f"{v:9.2e}" for v in per_point.mean(0).tolist()) + "  |gradient|")
        print(
            f"  {'':16s} "
            + " ".join(f"{v:9.2f}" for v in (mean_norm / per_point.mean(0)).tolist())
            + "  consistency"
        )
    print(f"  (consistency of pure noise: about {len(batches) ** -0.5:.2f})")


def fine_tune(policy, parameters: str, batches: list[dict], steps: int, lr: float):
    """A copy of the policy trained for `steps` on `batches` (cycled), only `parameters` left trainable."""
    tuned = copy.deepcopy(policy)
    attention = tuned.model.attention
    chosen = {
        "position weights": [attention.query_weight],
        "query bias": [attention.query_bias],
        "all parameters": list(tuned.parameters()),
    }[parameters]
    for parameter in tuned.parameters():
        parameter.requires_grad_(False)
    for parameter in chosen:
        parameter.requires_grad_(True)
    optimizer = torch.optim.Adam(chosen, lr=lr)
    tuned.train()
    start = int(tuned.optimizer_steps)
    for step in range(steps):
        loss, _ = tuned.forward(batches[step % len(batches)])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    tuned.optimizer_steps.fill_(start)
    return tuned


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--policy.path", dest="policy_path", required=True)
    parser.add_argument("--dataset.root", dest="dataset_root", required=True)
    parser.add_argument("--dataset.repo_id", dest="repo_id", default="local/forceps15")
    parser.add_argument("--batch_size", type=int, default=8, help="windows per batch (the quick preset's)")
    parser.add_argument("--train_batches", type=int, default=32, help="batches the arms train on, cycled")
    parser.add_argument("--held_batches", type=int, default=8, help="batches the losses are measured on")
    parser.add_argument("--steps", type=int, default=150, help="training steps per arm")
    parser.add_argument(
        "--lr",
        type=float,
        default=None,
        help="Adam's learning rate of the query arms (default: the preset's)",
    )
    parser.add_argument(
        "--control_lr",
        type=float,
        default=None,
        help="the all-parameters arm's (default: a tenth of the preset's; a fresh Adam at the peak rate first "
        "undoes some of what the decayed schedule settled)",
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    torch.manual_seed(args.seed)
    policy, preprocessor, _, cfg = load_policy(args.policy_path)
    if cfg.type != "tairnn":
        raise SystemExit(
            f"{args.policy_path} is a {cfg.type} checkpoint; only TAIRNN's queries read the state."
        )
    meta = LeRobotDatasetMetadata(args.repo_id, root=args.dataset_root)
    dataset = LeRobotDataset(
        args.repo_id, root=args.dataset_root, delta_timestamps=resolve_delta_timestamps(cfg, meta)
    )
    started = time.perf_counter()
    train = draw_batches(dataset, preprocessor, args.train_batches, args.batch_size, args.seed)
    held = draw_batches(dataset, preprocessor, args.held_batches, args.batch_size, args.seed + 1)
    print(
        f"{args.policy_path}: {len(train)} + {len(held)} batches of {args.batch_size} windows of "
        f"{cfg.sequence_length} steps from {args.dataset_root} ({time.perf_counter() - started:.0f} s)"
    )

    gradient_signal(policy, train[:16])

    lr = args.lr or cfg.optimizer_lr
    control_lr = args.control_lr or cfg.optimizer_lr / 10
    print(
        f"\nTraining from the checkpoint, {args.steps} steps of Adam at lr {lr:g} ({control_lr:g} for all "
        "parameters); losses on the measuring "
        "windows, without augmentation; logit SD over the tokens (range over the points):"
    )
    print(
        f"  {'arm':18s} " + " ".join(f"{k:>15s}" for k in LOSS_TERMS) + "  position part    bias part    time"
    )
    arms = [("checkpoint", policy, None)]
    for parameters in ("position weights", "query bias", "all parameters"):
        rate = control_lr if parameters == "all parameters" else lr
        started = time.perf_counter()
        tuned = fine_tune(policy, parameters, train, args.steps, rate)
        arms.append((parameters, tuned, time.perf_counter() - started))
    for name, model, seconds in arms:
        terms = losses(model, held)
        position_part, bias_part = logit_parts(model, held)
        print(
            f"  {name:18s} "
            + " ".join(f"{terms[k]:15.5f}" for k in LOSS_TERMS)
            + f"  {f'{position_part.min():.3f}-{position_part.max():.3f}':>13s}"
            + f"  {f'{bias_part.min():.3f}-{bias_part.max():.3f}':>11s}"
            + (f"  {seconds:5.0f} s" if seconds is not None else "")
        )


if __name__ == "__main__":
    main()
