"""Task logic: initial-state sampling, reward, success and visual distractors."""

import mujoco
import numpy as np

from gym_forceps import constants as C
from gym_forceps.geometry import axis_angle_quat, canonical_quat, mat_to_quat, quat_mul, unproject_to_plane

TASKS = ("approach", "pick_place")
# In words, as LeRobot's rollouts pass them to a policy (`observation["task"]`) and the recorder stores them.
TASK_DESCRIPTIONS = {
    "approach": "Approach the sphere with the forceps.",
    "pick_place": "Approach the sphere with the forceps, grasp it, and place it at the target.",
}
DISTRACTOR_LEVELS = ("none", "paper", "strong")


def tool_default_quat() -> np.ndarray:
    """Tool orientation with the shaft along TOOL_SHAFT_DIR and the jaws opening horizontally."""
    z = C.TOOL_SHAFT_DIR / np.linalg.norm(C.TOOL_SHAFT_DIR)
    x = np.array([z[1], -z[0], 0.0])
    x /= np.linalg.norm(x)
    return mat_to_quat(np.column_stack([x, np.cross(z, x), z]))


def area_centres(base_from_camera: np.ndarray, k: np.ndarray, height: int, width: int) -> dict:
    """Centres of the initial areas I-V: their image points un-projected onto the plane z = radius."""
    return {
        name: unproject_to_plane(fu * width, fv * height, C.SPHERE_REST_Z, base_from_camera, k)
        for name, (fu, fv) in C.AREA_IMAGE_POINTS.items()
    }


def sample_sphere_position(rng: np.random.Generator, centre: np.ndarray) -> np.ndarray:
    offset = rng.uniform(-C.AREA_HALF_SIZE, C.AREA_HALF_SIZE, size=2)
    return np.array([centre[0] + offset[0], centre[1] + offset[1], C.SPHERE_REST_Z])


def sample_place_position(rng: np.random.Generator, sphere_pos: np.ndarray) -> np.ndarray:
    """A resting sphere position on the mat, in view and at least PLACE_MIN_SEPARATION from the sphere."""
    while True:
        xy = rng.uniform(-C.PLACE_HALF_RANGE, C.PLACE_HALF_RANGE, size=2)
        if np.linalg.norm(xy - sphere_pos[:2]) >= C.PLACE_MIN_SEPARATION:
            return np.array([xy[0], xy[1], C.SPHERE_REST_Z])


def sample_tool_start(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Tool-tip start position and orientation: raised above the mat, in view, slightly varied."""
    pos = C.TOOL_START_POS + rng.uniform(-1, 1, size=3) * C.TOOL_START_POS_RANGE
    axis = rng.normal(size=3)
    tilt = axis_angle_quat(axis, rng.uniform(-C.TOOL_START_ROT_RANGE, C.TOOL_START_ROT_RANGE))
    return pos, canonical_quat(quat_mul(tilt, tool_default_quat()))


def shaped_reward(distance_mm: float) -> float:
    """max(0, 1 - d/100 mm): non-negative, 1 at the target, so an episode's max reward encodes its min
    distance."""
    return max(0.0, 1.0 - distance_mm / C.REWARD_DISTANCE_SCALE_MM)


class Distractors:
    """Per-episode (and, at level "strong", per-step) visual randomisation, done in place on the compiled
    model: light poses and intensities, material glare, and the pre-allocated distractor geoms.

    Levels: "none" keeps the compiled look; "paper" varies light position/intensity and the glare
    (specular/shininess) of mat and sphere per episode, the key light always casting the tool's shadow;
    "strong" adds lights moving every step, shadow-casting occluders above the view, glare spots,
    blood-like patches and distractor objects on the mat.
    """

    def __init__(self, model: mujoco.MjModel, level: str):
        if level not in DISTRACTOR_LEVELS:
            raise ValueError(f"distractors must be one of {DISTRACTOR_LEVELS}, got {level!r}")
        self.level = level
        self.model = model
        light = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_LIGHT, n)  # noqa: E731
        geom = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
        mat = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL, n)  # noqa: E731
        self.key, self.scope = light("key"), light("scope")
        self.extra = [light("extra0"), light("extra1")]
        self.mats = [mat("mat"), mat("sphere")]
        self.blood = [geom(f"blood{i}") for i in range(4)]
        self.glare = [geom(f"glare{i}") for i in range(3)]
        self.objects = [geom(f"object{i}") for i in range(3)]
        self.occluders = [geom("occluder0"), geom("occluder1")]
        self.slots = self.blood + self.glare + self.objects + self.occluders
        # Compiled defaults, restored at every reset.
        self.light_pos0 = model.light_pos.copy()
        self.light_dir0 = model.light_dir.copy()
        self.light_diffuse0 = model.light_diffuse.copy()
        self.light_specular0 = model.light_specular.copy()
        self.mat_specular0 = model.mat_specular.copy()
        self.mat_shininess0 = model.mat_shininess.copy()
        self.slot_rgba0 = {g: model.geom_rgba[g].copy() for g in self.slots}
        self.slot_quat0 = {g: model.geom_quat[g].copy() for g in self.slots}
        self._extra_phase = np.zeros((2, 2))

    def reset(self, rng: np.random.Generator, keep_clear: list[np.ndarray]) -> None:
        """Randomise the look of a new episode. Distractor geoms stay 25 mm clear of `keep_clear` points."""
        m = self.model
        m.light_pos[:] = self.light_pos0
        m.light_dir[:] = self.light_dir0
        m.light_diffuse[:] = self.light_diffuse0
        m.light_specular[:] = self.light_specular0
        m.mat_specular[:] = self.mat_specular0
        m.mat_shininess[:] = self.mat_shininess0
        for g in self.slots:
            m.geom_pos[g] = (0.0, 0.0, -1.0)
            m.geom_rgba[g] = self.slot_rgba0[g]  # compiled with alpha 0: hidden
        if self.level == "none":
            return
        # "paper": light position / intensity and glare vary per episode; the key light keeps its shadow.
        shift = rng.uniform([-0.06, -0.06, -0.06], [0.06, 0.06, 0.04])
        m.light_pos[self.key] = self.light_pos0[self.key] + shift
        m.light_dir[self.key] = _unit(-m.light_pos[self.key] + rng.uniform(-0.02, 0.02, size=3))
        m.light_diffuse[self.key] = self.light_diffuse0[self.key] * rng.uniform(0.7, 1.25)
        m.light_diffuse[self.scope] = self.light_diffuse0[self.scope] * rng.uniform(0.6, 1.4)
        m.light_specular[self.scope] = rng.uniform(0.2, 0.8)
        for i in self.mats:
            m.mat_specular[i] = rng.uniform(0.2, 0.9)
            m.mat_shininess[i] = rng.uniform(0.2, 0.9)
        if self.level == "paper":
            return
        # "strong": extra lights, occluders, glare spots, blood patches, objects.
        for light in self.extra:
            m.light_diffuse[light] = rng.uniform(0.15, 0.4)
            m.light_specular[light] = rng.uniform(0.1, 0.5)
        self._extra_phase = rng.uniform(0, 2 * np.pi, size=(2, 2))
        for g in self.blood:
            self._place_on_mat(g, rng, keep_clear, z=0.0002)
        for g in self.glare:
            self._place_on_mat(g, rng, keep_clear, z=0.0003)
        for g in self.objects:
            self._place_on_mat(g, rng, keep_clear, z=0.003)
        m.geom_rgba[self.objects[2], :3] = rng.uniform(0.2, 0.9, size=3)
        for g in self.occluders:
            # Between the key light and the mat, above the camera: out of view, but its shadow is not.
            s = rng.uniform(0.4, 0.5)
            xy = rng.uniform(-0.05, 0.05, size=2)
            m.geom_pos[g] = (1 - s) * m.light_pos[self.key] + s * np.array([xy[0], xy[1], 0.0])
            m.geom_pos[g, 2] = max(m.geom_pos[g, 2], C.CAMERA_POS[2] + 0.05)
            m.geom_rgba[g, 3] = 1.0

    def step(self, rng: np.random.Generator) -> None:
        """Per-step changes ("strong" only): the extra lights wander and glare spots flicker."""
        if self.level != "strong":
            return
        m = self.model
        self._extra_phase += rng.uniform(0.05, 0.25, size=(2, 2))
        for i, light in enumerate(self.extra):
            ox, oy = 0.08 * np.sin(self._extra_phase[i])
            m.light_pos[light] = (ox, oy, 0.25)
            m.light_dir[light] = _unit(np.array([-ox, -oy, -0.25]))
        for g in self.glare:  # opaque (transparency costs a render pass); flicker by brightness
            m.geom_rgba[g, :3] = self.slot_rgba0[g][:3] * rng.uniform(0.6, 1.0)

    def _place_on_mat(self, g, rng, keep_clear, z):
        m = self.model
        for _ in range(50):
            xy = rng.uniform(-C.MAT_HALF_SIZE + 0.01, C.MAT_HALF_SIZE - 0.01, size=2)
            if all(np.linalg.norm(xy - p[:2]) > 0.025 for p in keep_clear):
                break
        m.geom_pos[g] = (xy[0], xy[1], z)
        yaw = rng.uniform(0, np.pi)
        m.geom_quat[g] = quat_mul(axis_angle_quat([0.0, 0.0, 1.0], yaw), self.slot_quat0[g])
        m.geom_rgba[g, 3] = 1.0


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)
