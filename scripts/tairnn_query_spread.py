"""Do a TAIRNN checkpoint's attention maps depend on where the tool is?

Prints, per attention point, the SD over the image tokens of the attention logits' part that comes from the
end-effector position and of the part that comes from the query bias, averaged over frames of a dataset.

    python scripts/tairnn_query_spread.py --policy.path=outputs/demo/train/tairnn/checkpoints/last/pretrained_model \
        --dataset.root=outputs/demo/data
"""

import argparse

import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_tairnn.evaluate import load_policy


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--policy.path", dest="policy_path", required=True)
    parser.add_argument("--dataset.root", dest="dataset_root", required=True)
    parser.add_argument("--dataset.repo_id", dest="repo_id", default="local/forceps15")
    parser.add_argument("--frames", type=int, default=300, help="frames sampled evenly from the dataset")
    args = parser.parse_args()

    policy, preprocessor, _, cfg = load_policy(args.policy_path)
    if cfg.type != "tairnn":
        raise SystemExit(
            f"{args.policy_path} is a {cfg.type} checkpoint; only TAIRNN's queries read the state."
        )
    dataset = LeRobotDataset(args.repo_id, root=args.dataset_root)
    indices = torch.linspace(0, len(dataset) - 1, min(args.frames, len(dataset))).long().tolist()
    frames = [dataset[i] for i in indices]
    batch = preprocessor(
        {key: torch.stack([f[key] for f in frames]) for key in (cfg.image_key, "observation.state")}
    )
    with torch.no_grad():
        position = policy.model.end_effector_position(batch["observation.state"])
        position_part, bias_part = policy.model.attention.logit_spread(batch[cfg.image_key], position)
    print(f"{len(frames)} frames of {args.dataset_root}; logit SD over the tokens, per attention point:")
    print("  from the end-effector position:", " ".join(f"{v:6.2f}" for v in position_part.tolist()))
    print("  from the query bias:           ", " ".join(f"{v:6.2f}" for v in bias_part.tolist()))


if __name__ == "__main__":
    main()
