"""Whether an earlier commit records the same demonstrations as the installed code, file by file.

`EQUIVALENT_HASHES` (envs/gym_forceps/hashes.py) and `EQUIVALENT_RECORDER_SHA256` (lerobot_tairnn/record.py)
list the hashes of earlier versions whose datasets and evaluations are still reused. A hash belongs there only
once a recording made with that version came out the same as the installed code's. This script makes both
recordings with the same settings and compares them:

    python scripts/compare_recordings.py --commit 837960c [--against HEAD] [--episodes 5] [--seed 0] \
        [--output_dir outputs/compare-837960c] [--recorder_flag --env.distractors=strong]
    python scripts/compare_recordings.py --roots outputs/compare-837960c/old outputs/compare-837960c/new

The code of `--commit` (and of `--against`, default the installed code) runs from `git archive` unpacked into
the output folder, ahead of the installed package on PYTHONPATH, with this venv's libraries. Each file of the two
datasets is reported as identical bytes, the same values (parquet tables, JSON), or what differs;
`meta/camera_info.json` may differ only in its hashes and in the options one version does not record. When
everything matches, the script prints the entries to add to the two lists. Exit status 0 when the recordings
match, 1 when they differ.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tarfile
from io import BytesIO
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from lerobot_tairnn.training_jobs import child_env

REPO = Path(__file__).resolve().parents[1]
HASH_KEYS = {  # camera_info section -> the hashes it holds, and the list an old one of them is added to
    "env": {
        "scene_sha256": "EQUIVALENT_HASHES['scene_sha256'] in envs/gym_forceps/hashes.py",
        "constants_sha256": "EQUIVALENT_HASHES['constants_sha256'] in envs/gym_forceps/hashes.py",
        "code_sha256": "EQUIVALENT_HASHES['code_sha256'] in envs/gym_forceps/hashes.py",
    },
    "recording": {"recorder_sha256": "EQUIVALENT_RECORDER_SHA256 in lerobot_tairnn/record.py"},
}
# Written while recording and left behind: what the dataset is made of does not depend on them.
SKIPPED = (".recorder_checkpoint", "images")


def export_commit(rev: str, dest: Path) -> str:
    """Unpack the tree of `rev` into `dest` (no checkout, no worktree registered); returns its full hash."""
    try:
        commit = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "--verify", f"{rev}^{{commit}}"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (subprocess.CalledProcessError, FileNotFoundError) as e:
        raise SystemExit(f"{rev!r} is not a commit of the git repository at {REPO} ({e}).") from e
    archive = subprocess.run(["git", "-C", str(REPO), "archive", commit], capture_output=True, check=True)
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    with tarfile.open(fileobj=BytesIO(archive.stdout)) as tar:
        tar.extractall(dest, filter="data")
    return commit


def code_env(code: Path | None) -> dict[str, str]:
    """Environment that imports lerobot_tairnn and gym_forceps from `code` (None: the installed ones)."""
    if code is None:
        return child_env(HF_HUB_OFFLINE="1")
    path = [str(code), str(code / "envs"), *filter(None, [os.environ.get("PYTHONPATH")])]
    return child_env(HF_HUB_OFFLINE="1", PYTHONPATH=os.pathsep.join(path))


def check_imported_from(code: Path) -> None:
    """Refuse to go on if the packages would not be imported from `code` (a recording of the wrong code).

    Python puts the working directory first on sys.path, so the probe, like the recorder, runs from `code`."""
    probe = "import gym_forceps, lerobot_tairnn; print(gym_forceps.__file__); print(lerobot_tairnn.__file__)"
    out = subprocess.run(
        [sys.executable, "-c", probe],
        env=code_env(code),
        cwd=code,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    stray = [p for p in out if not Path(p).resolve().is_relative_to(code.resolve())]
    if stray:
        raise SystemExit(f"the code exported to {code} is not what Python imports ({', '.join(stray)}).")


def record(code: Path | None, root: Path, episodes: int, seed: int, flags: list[str]) -> None:
    if root.exists():
        shutil.rmtree(root)
    if code is not None:
        check_imported_from(code)
    command = [
        sys.executable,
        "-m",
        "lerobot_tairnn.record",
        "--dataset.repo_id=local/compare",
        f"--dataset.root={root}",
        f"--dataset.num_episodes={episodes}",
        f"--seed={seed}",
        *flags,
    ]
    print(f"recording {episodes} episodes with the code of {code or 'the installed package'} into {root}")
    proc = subprocess.run(command, env=code_env(code), cwd=code or REPO, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")


def dataset_files(root: Path) -> set[str]:
    return {
        str(p.relative_to(root))
        for p in root.rglob("*")
        if p.is_file() and p.relative_to(root).parts[0] not in SKIPPED
    }


def compare_parquet(a: Path, b: Path) -> str | None:
    """None when the two tables hold the same values, else what differs."""
    ta, tb = pq.read_table(a), pq.read_table(b)
    if ta.schema.names != tb.schema.names:
        return f"other columns ({ta.schema.names} against {tb.schema.names})"
    if ta.num_rows != tb.num_rows:
        return f"{ta.num_rows} rows against {tb.num_rows}"
    for name in ta.schema.names:
        ca, cb = ta.column(name), tb.column(name)
        if not ca.equals(cb):
            values_a, values_b = ca.to_pylist(), cb.to_pylist()
            row = next(i for i, (x, y) in enumerate(zip(values_a, values_b, strict=True)) if x != y)
            return f"column {name!r} first differs at row {row}: {values_a[row]!r} against {values_b[row]!r}"
    return None


def compare_video(a: Path, b: Path) -> str | None:
    """None when two videos whose bytes differ decode to the same frames, else what differs."""
    import av

    def frames(path: Path) -> list[np.ndarray]:
        with av.open(str(path)) as container:
            return [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]

    fa, fb = frames(a), frames(b)
    if len(fa) != len(fb):
        return f"{len(fa)} frames against {len(fb)}"
    worst = max(
        (int(np.abs(x.astype(int) - y.astype(int)).max()) for x, y in zip(fa, fb, strict=True)), default=0
    )
    return f"{len(fa)} frames, largest pixel difference {worst}" if worst else None


def split_camera_info(info: dict) -> tuple[dict, dict]:
    """(the hashes, everything else) of a camera_info.json."""
    hashes, rest = {}, json.loads(json.dumps(info))
    for section, keys in HASH_KEYS.items():
        for key in keys:
            value = rest.get(section, {}).pop(key, None)
            if value is not None:
                hashes[key] = value
    return hashes, rest


def flatten(value, prefix: str = "") -> dict[str, object]:
    if isinstance(value, dict):
        return {k: v for key, item in value.items() for k, v in flatten(item, f"{prefix}{key}.").items()}
    return {prefix.rstrip("."): value}


def compare_camera_info(a: Path, b: Path) -> tuple[list[str], list[str], dict, dict]:
    """(settings that differ, settings only one of the two records, old hashes, new hashes)."""
    hashes_a, rest_a = split_camera_info(json.loads(a.read_text()))
    hashes_b, rest_b = split_camera_info(json.loads(b.read_text()))
    flat_a, flat_b = flatten(rest_a), flatten(rest_b)
    differing = [
        f"{k}: {flat_a[k]!r} against {flat_b[k]!r}"
        for k in flat_a.keys() & flat_b.keys()
        if flat_a[k] != flat_b[k]
    ]
    only = [
        f"{k} only in {name} ({flat[k]!r})"
        for name, flat, other in (("the first", flat_a, flat_b), ("the second", flat_b, flat_a))
        for k in flat.keys() - other.keys()
    ]
    return sorted(differing), sorted(only), hashes_a, hashes_b


def compare_roots(old: Path, new: Path) -> bool:
    """Print the comparison of two recordings; True when they hold the same data."""
    for root in (old, new):
        if not (root / "meta" / "info.json").is_file():
            raise SystemExit(f"{root} is not a LeRobot dataset (no meta/info.json): record it first.")
    same = True
    files_old, files_new = dataset_files(old), dataset_files(new)
    for rel in sorted(files_old ^ files_new):
        same = False
        print(f"DIFFERS   {rel}: only in {old if rel in files_old else new}")
    camera_info = "meta/camera_info.json"
    for rel in sorted((files_old & files_new) - {camera_info}):
        a, b = old / rel, new / rel
        if a.read_bytes() == b.read_bytes():
            print(f"identical {rel}")
            continue
        if rel.endswith(".parquet"):
            difference = compare_parquet(a, b)
        elif rel.endswith(".json"):
            # LeRobot writes stats.json's features in an order that changes from process to process.
            difference = None if json.loads(a.read_text()) == json.loads(b.read_text()) else "other values"
        elif rel.endswith(".mp4"):
            difference = compare_video(a, b)
        else:
            difference = "bytes differ"
        same &= difference is None
        print(f"same values {rel} (bytes differ)" if difference is None else f"DIFFERS   {rel}: {difference}")
    if camera_info in files_old & files_new:
        differing, only, hashes_old, hashes_new = compare_camera_info(old / camera_info, new / camera_info)
        for line in differing:
            print(f"DIFFERS   {camera_info}: {line}")
        for line in only:
            print(f"note      {camera_info}: {line}")
        same &= not differing
        print_entries(hashes_old, hashes_new, same)
    print(f"{old} and {new} hold {'the same data' if same else 'different data'}.")
    return same


def listed_equivalents() -> dict[str, dict[str, str]]:
    """The installed equivalence lists, by hash key."""
    from gym_forceps.hashes import EQUIVALENT_HASHES

    from lerobot_tairnn.record import EQUIVALENT_RECORDER_SHA256

    return {**EQUIVALENT_HASHES, "recorder_sha256": EQUIVALENT_RECORDER_SHA256}


def print_entries(hashes_old: dict, hashes_new: dict, same: bool) -> None:
    """What the first recording's hashes need in the installed equivalence lists, given the comparison."""
    changed = {k: v for k, v in hashes_old.items() if hashes_new.get(k) not in (None, v)}
    if not changed:
        print("The hashes are the same (or not recorded): nothing to list.")
        return
    listed = listed_equivalents()
    for key, value in changed.items():
        target = next(lists[key] for lists in HASH_KEYS.values() if key in lists)
        is_listed = value in listed.get(key, {})
        if same and is_listed:
            print(f"{key} {value[:12]}... is already listed as equivalent ({target}).")
        elif same:
            print(
                f'to reuse the first recording\'s data, add to {target}:\n    "{value}": "<date>, <what changed>",'
            )
        elif is_listed:
            print(
                f"WARNING: {key} {value[:12]}... is listed as equivalent in {target}, yet its data differs: remove it."
            )
        else:
            print(
                f"{key} {value[:12]}... differs from {hashes_new[key][:12]}... and so does the data: do not list it."
            )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--commit", help="the earlier commit whose recording is compared")
    parser.add_argument("--against", help="the commit to compare it with (default: the installed code)")
    parser.add_argument(
        "--roots", nargs=2, type=Path, metavar=("FIRST", "SECOND"), help="compare two recordings"
    )
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output_dir", type=Path)
    parser.add_argument("--recorder_flag", action="append", default=[], help="a flag for both recorders")
    args = parser.parse_args(argv)
    if args.roots:
        return 0 if compare_roots(*args.roots) else 1
    if not args.commit:
        parser.error("give --commit REV (or --roots FIRST SECOND)")
    out = args.output_dir or REPO / "outputs" / f"compare-{args.commit}"
    sides = []
    for name, rev in (("old", args.commit), ("new", args.against)):
        code = None
        if rev is not None:
            code = out / f"code-{name}"
            print(f"{rev} is {export_commit(rev, code)}")
        record(code, out / name, args.episodes, args.seed, args.recorder_flag)
        sides.append(out / name)
    return 0 if compare_roots(*sides) else 1


if __name__ == "__main__":
    sys.exit(main())
