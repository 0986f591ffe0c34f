"""What a dataset or an evaluation records of the simulation it was made on, and how to compare that.

Three SHA-256 hashes, each over one part of the simulation: the scene file, the constants module (by value)
and the code of the env, its tasks, the scripted expert and their geometry (by syntax tree). The recorder
stores them in `meta/camera_info.json`, the evaluator in `run_info.json`, so demonstrations or results from
another simulation are not mixed in. Comments, docstrings and layout do not change any of them: an edit that
changes nothing the simulation does should not force a re-recording and hours of retraining.
"""

import ast
import hashlib
import json
from importlib import resources

import numpy as np

from gym_forceps import constants as C

SCENE_XML = resources.files("gym_forceps") / "assets" / "forceps_scene.xml"
# This module is not among them, so changing how the hashes are taken does not change them.
CODE_MODULES = ("env", "tasks", "expert", "geometry")

# What each hash covers, as named in the errors.
HASHED_PARTS = {
    "scene_sha256": "the forceps scene (gym_forceps/assets/forceps_scene.xml: bodies, masses, contacts, lights)",
    "constants_sha256": (
        "the simulation constants (gym_forceps/constants.py: camera pose, workspace, initial areas, "
        "sampling ranges)"
    ),
    "code_sha256": (
        "the simulation and expert code (gym_forceps/env.py, tasks.py, expert.py, geometry.py: stepping, "
        "resets, disturbances, scoring, the scripted demonstrations)"
    ),
}


# Hashes of earlier versions that simulate what the installed one does, with its defaults: an edit that only
# adds an option whose default keeps the old behaviour, or an attribute that nothing simulated reads, lists the
# hash it replaces here once a recording with the old code came out byte for byte the new one's, so that datasets
# and evaluations made before it are still reused (`python scripts/compare_recordings.py --commit <old>` makes
# the recordings, compares them and prints the entry). Old hash -> what changed.
EQUIVALENT_HASHES = {
    "code_sha256": {
        "d9f83ad8daf41e1a08a9d6e1af2ed10abb0dc6ffb3a87d27d4a503b91465536b": (
            "2026-12-19, the env's task_description (read by LeRobot's rollouts; what the env simulates and "
            "draws is unchanged)"
        ),
        "1be6447b58d0cfea9829a9d21d508ad0c708e3144da6753d61bae800c7f59be6": (
            "2026-12-20, the expert's approach_variation (default 1: the draws of the expert before it)"
        ),
        "de793d79d9352eeb60b1fb008d67d6adc9ef708bd7983ef2d2948a043098a36a": (
            "2026-12-21, the expert's approach_steps (default 28-37 steps, the range it drew from before)"
        ),
        "43fbe2568ba7bf6ff0a48b2d609b5bd5680a17facd17ad3fd11bd3acd4fd8f27": (
            "2026-12-23, the env's hide_tool_from_step (default None: the tool is always drawn, as before)"
        ),
        "7a364c25dfd9cf9b0744c8b8b133f27f2c34b1f8710bfa420bcc3972af55b5aa": (
            "2026-12-24, the env's hide_tool_until_step (default None: hidden to the end, as before)"
        ),
    },
}


def scene_sha256() -> str:
    """SHA-256 of the scene file the env simulates (bodies, masses, friction, contacts, lights)."""
    return hashlib.sha256(SCENE_XML.read_bytes()).hexdigest()


def constants_sha256() -> str:
    """SHA-256 of the values in `gym_forceps.constants` (camera pose, workspace, initial areas, sampling
    ranges, success radius), which the scene file does not hold; computed from the values, not the text."""

    def plain(value):
        if isinstance(value, np.ndarray | np.generic):
            return value.tolist()
        if isinstance(value, dict):
            return {str(k): plain(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [plain(v) for v in value]
        return value

    values = {name: plain(value) for name, value in vars(C).items() if name.isupper()}
    return hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()


def without_docstrings(tree: ast.AST) -> ast.AST:
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                if isinstance(body[0].value.value, str):
                    node.body = body[1:] or [ast.Pass()]
    return tree


def code_sha256() -> str:
    """SHA-256 of the syntax trees of the env, task, expert and geometry modules (without docstrings, and
    without comments and layout, which the tree does not hold)."""
    digest = hashlib.sha256()
    for name in CODE_MODULES:
        source = (resources.files("gym_forceps") / f"{name}.py").read_text()
        digest.update(f"{name}\0{ast.dump(without_docstrings(ast.parse(source)))}\0".encode())
    return digest.hexdigest()


def simulation_hashes() -> dict[str, str]:
    """The hashes of the installed simulation, as datasets and evaluations record them."""
    return {
        "scene_sha256": scene_sha256(),
        "constants_sha256": constants_sha256(),
        "code_sha256": code_sha256(),
    }


def compare_hashes(recorded: dict) -> tuple[list[str], list[str]]:
    """Compare the hashes a dataset or evaluation recorded with the installed simulation's.

    Returns (one phrase per part that differs, the hash keys it does not record: it predates them). A hash
    listed in EQUIVALENT_HASHES counts as the installed one.
    """
    installed = simulation_hashes()
    differing, absent = [], []
    for key, part in HASHED_PARTS.items():
        stored = recorded.get(key)
        if stored is None:
            absent.append(key)
        elif stored != installed[key] and stored not in EQUIVALENT_HASHES.get(key, {}):
            differing.append(f"{part} ({key} {stored[:12]}..., installed {installed[key][:12]}...)")
    return differing, absent
