"""The forceps environment: a tool tip commanded by absolute poses, seen by a fixed endoscope camera."""

import os

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from gym_forceps import constants as C
from gym_forceps import tasks
from gym_forceps.geometry import (
    canonical_quat,
    intrinsics,
    look_at_mat,
    mat_to_quat,
    project,
    quat_angle,
    slerp,
)
from gym_forceps.hashes import SCENE_XML

EGL_HINT = (
    "MuJoCo could not create an offscreen OpenGL context (MUJOCO_GL={gl}). With MUJOCO_GL=egl install the "
    "Debian packages `libegl1 libegl-mesa0 libgl1-mesa-dri` (or use MUJOCO_GL=osmesa with `libosmesa6`)."
)


# Not among the groups a default scene option draws (0-2), so only the env's own options decide on the tool.
TOOL_GEOM_GROUP = 5


class ForcepsEnv(gym.Env):
    """Forceps approach / pick-and-place in MuJoCo.

    Frames: the robot base frame is the MuJoCo world frame (metres, z up, mat surface at z = 0).

    `task` ("approach" or "pick_place") and `task_description`, the task in words, are attributes, which
    LeRobot's rollouts read from every env of their vector env.

    Observation: {"pixels": (H, W, 3) uint8 endoscope image, "agent_pos": float32 (7,) tool-tip position
    (m) and tool orientation quaternion (w, x, y, z), w >= 0}.

    Action: the absolute next tool-tip pose, (x, y, z, qw, qx, qy, qz), plus with `action_dim=8` the gripper
    opening in [0, 1] (1 = open); with 7-D actions the jaws stay open. The position is clipped to the
    workspace box (constants.WORKSPACE_LOW/HIGH, wider than the camera view), a step is shortened to at
    most MAX_STEP_TRANSLATION / MAX_STEP_ROTATION, and the quaternion is normalised. Non-finite values, a
    wrong shape or a (near-)zero quaternion raise ValueError. Within a control period the mocap target
    moves linearly in position and by slerp in orientation.

    Reward (non-negative): approach, max(0, 1 - distance_mm / 100) with the tip-to-sphere-centre distance;
    pick_place, the same plus 1 once the sphere is placed and released. `terminated` is always False
    (evaluation runs all steps; the time limit truncates).

    Info (at reset and every step): distance_mm (tool tip to sphere centre, 3-D), min_distance_mm and
    steps_to_min_distance (this episode so far; 0 at reset), is_success (approach: the tip has been within
    SUCCESS_RADIUS; pick_place: the sphere rests within PLACE_TOLERANCE of place_position() with the
    gripper open and no jaw touching it; both latch), initial_area ("I".."V") and tool_in_view (the tip
    projects into the image, in front of the camera).

    hide_tool_from_step: from this control step on (0: from the frame `reset()` returns), the tool (jaws,
    clevis and shaft) is left out of the rendered frames, and so is its shadow, as when it leaves the
    endoscope's view or smoke hides it; it still moves, touches the sphere and reports its pose in
    `agent_pos`. None (the default) always shows it. hide_tool_until_step: with hide_tool_from_step, the
    tool is drawn again from this control step on, so only the steps in between lose it (None: to the end).

    reset(options={"initial_area": "III"}) puts the sphere in that area (paper Fig. 4; sampled uniformly
    otherwise); other option keys are ignored. The renderer is created at the first render, so the env
    can be built in a parent process of AsyncVectorEnv.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": round(C.CONTROL_FPS)}

    def __init__(
        self,
        task: str = "approach",
        obs_height: int = 64,
        obs_width: int = 64,
        fps: float = C.CONTROL_FPS,
        distractors: str = "paper",
        action_dim: int = 7,
        render_mode: str = "rgb_array",
        hide_tool_from_step: int | None = None,
        hide_tool_until_step: int | None = None,
    ):
        if task not in tasks.TASKS:
            raise ValueError(f"task must be one of {tasks.TASKS}, got {task!r}")
        if action_dim not in (7, 8):
            raise ValueError(f"action_dim must be 7 or 8, got {action_dim}")
        if render_mode != "rgb_array":
            raise ValueError(f"render_mode must be 'rgb_array', got {render_mode!r}")
        if hide_tool_from_step is not None and (
            isinstance(hide_tool_from_step, bool) or hide_tool_from_step < 0
        ):
            raise ValueError(
                f"hide_tool_from_step must be a control step >= 0 or None (never hide), got {hide_tool_from_step!r}"
            )
        if hide_tool_until_step is not None and (
            hide_tool_from_step is None
            or isinstance(hide_tool_until_step, bool)
            or hide_tool_until_step <= hide_tool_from_step
        ):
            raise ValueError(
                "hide_tool_until_step must be a control step after hide_tool_from_step (which it needs), or "
                f"None (hidden to the end), got {hide_tool_until_step!r} with hide_tool_from_step="
                f"{hide_tool_from_step!r}"
            )
        self.hide_tool_from_step = None if hide_tool_from_step is None else int(hide_tool_from_step)
        self.hide_tool_until_step = None if hide_tool_until_step is None else int(hide_tool_until_step)
        self.task, self.action_dim, self.render_mode = task, action_dim, render_mode
        # LeRobot's rollout asks every env of its vector env for this; in an AsyncVectorEnv a missing
        # attribute ends the worker, and the rollout with it.
        self.task_description = tasks.TASK_DESCRIPTIONS[task]
        self.obs_height, self.obs_width, self.fps = int(obs_height), int(obs_width), float(fps)
        self.metadata = {**self.metadata, "render_fps": round(fps)}

        self.model = mujoco.MjModel.from_xml_path(str(SCENE_XML))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.model.vis.global_.offwidth = max(m.vis.global_.offwidth, self.obs_width)
        self.model.vis.global_.offheight = max(m.vis.global_.offheight, self.obs_height)
        n_substeps = max(1, round(1.0 / (self.fps * m.opt.timestep)))
        chunks = np.array_split(np.arange(n_substeps), min(C.N_INTERP_CHUNKS, n_substeps))
        self._chunk_steps = [len(c) for c in chunks]
        self._chunk_fracs = np.cumsum(self._chunk_steps) / n_substeps

        name2id = lambda kind, name: mujoco.mj_name2id(m, kind, name)  # noqa: E731
        self._camera_id = name2id(mujoco.mjtObj.mjOBJ_CAMERA, C.CAMERA_NAME)
        m.cam_pos[self._camera_id] = C.CAMERA_POS
        m.cam_quat[self._camera_id] = mat_to_quat(look_at_mat(C.CAMERA_POS, C.CAMERA_TARGET))
        m.cam_fovy[self._camera_id] = C.CAMERA_FOVY_DEG
        self._sphere_qpos = m.jnt_qposadr[name2id(mujoco.mjtObj.mjOBJ_JOINT, "sphere")]
        self._tool_qpos = m.jnt_qposadr[name2id(mujoco.mjtObj.mjOBJ_JOINT, "tool")]
        jaws = ("jaw_left", "jaw_right")
        self._jaw_qpos = [m.jnt_qposadr[name2id(mujoco.mjtObj.mjOBJ_JOINT, n)] for n in jaws]
        self._jaw_geoms = [name2id(mujoco.mjtObj.mjOBJ_GEOM, n) for n in jaws]
        self._sphere_geom = name2id(mujoco.mjtObj.mjOBJ_GEOM, "sphere")
        self._scene_options = None
        if self.hide_tool_from_step is not None:
            # A geom group of its own lets one scene option leave the tool out of a frame and the other keep it;
            # groups only decide what is drawn, never what collides.
            tool_geoms = [name2id(mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("clevis", "shaft", *jaws)]
            m.geom_group[tool_geoms] = TOOL_GEOM_GROUP
            shown, hidden = mujoco.MjvOption(), mujoco.MjvOption()
            shown.geomgroup[TOOL_GEOM_GROUP] = 1
            hidden.geomgroup[TOOL_GEOM_GROUP] = 0
            self._scene_options = (shown, hidden)
        self._distractors = tasks.Distractors(m, distractors)
        self.distractors = distractors
        mujoco.mj_forward(m, self.data)
        self._k = intrinsics(C.CAMERA_FOVY_DEG, self.obs_height, self.obs_width)
        self._base_from_camera = self._camera_extrinsics()
        h, w = self.obs_height, self.obs_width
        self.area_centres = tasks.area_centres(self._base_from_camera, self._k, h, w)

        self.observation_space = spaces.Dict(
            {
                "pixels": spaces.Box(0, 255, (self.obs_height, self.obs_width, 3), np.uint8),
                "agent_pos": spaces.Box(-1.0, 1.0, (7,), np.float32),
            }
        )
        low = np.concatenate([C.WORKSPACE_LOW, -np.ones(4), [0.0]])[:action_dim].astype(np.float32)
        high = np.concatenate([C.WORKSPACE_HIGH, np.ones(4), [1.0]])[:action_dim].astype(np.float32)
        self.action_space = spaces.Box(low, high, dtype=np.float32)
        self._renderer = None
        self._place = np.zeros(3)
        self._target_pos, self._target_quat = np.zeros(3), np.array([1.0, 0, 0, 0])
        self._gripper, self._step_count, self.initial_area = 1.0, 0, "I"
        self._min_distance_mm, self._steps_to_min, self._success = np.inf, 0, False

    # ----------------------------------------------------------------------------------------- gym API
    def reset(self, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        area = (options or {}).get("initial_area")
        if area is None:
            area = C.AREA_NAMES[int(rng.integers(len(C.AREA_NAMES)))]
        if area not in C.AREA_NAMES:
            raise ValueError(f"options['initial_area'] must be one of {C.AREA_NAMES}, got {area!r}")
        self.initial_area = area
        sphere = tasks.sample_sphere_position(rng, self.area_centres[area])
        self._place = tasks.sample_place_position(rng, sphere)
        self._target_pos, self._target_quat = tasks.sample_tool_start(rng)
        self._distractors.reset(rng, keep_clear=[sphere, self._place])

        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[self._sphere_qpos : self._sphere_qpos + 7] = [*sphere, 1.0, 0.0, 0.0, 0.0]
        d.qpos[self._tool_qpos : self._tool_qpos + 3] = self._target_pos
        d.qpos[self._tool_qpos + 3 : self._tool_qpos + 7] = self._target_quat
        d.qpos[self._jaw_qpos] = C.JAW_OPEN
        d.mocap_pos[0], d.mocap_quat[0] = self._target_pos, self._target_quat
        self._gripper = 1.0
        d.ctrl[:] = C.JAW_OPEN
        mujoco.mj_forward(self.model, d)
        self._step_count, self._success = 0, False
        self._min_distance_mm, self._steps_to_min = np.inf, 0
        return self._observation(), self._info()

    def step(self, action):
        pos, quat, gripper = self._parse_action(action)
        delta = pos - self._target_pos
        norm = float(np.linalg.norm(delta))
        if norm > C.MAX_STEP_TRANSLATION:
            pos = self._target_pos + delta * (C.MAX_STEP_TRANSLATION / norm)
        angle = quat_angle(self._target_quat, quat)
        if angle > C.MAX_STEP_ROTATION:
            quat = slerp(self._target_quat, quat, C.MAX_STEP_ROTATION / angle)
        positions = self._target_pos + self._chunk_fracs[:, None] * (pos - self._target_pos)
        quats = slerp(self._target_quat, quat, self._chunk_fracs)
        self._target_pos, self._target_quat, self._gripper = pos, canonical_quat(quat), gripper
        d, m = self.data, self.model
        d.ctrl[:] = C.JAW_CLOSED + gripper * (C.JAW_OPEN - C.JAW_CLOSED)
        self._distractors.step(self.np_random)
        for p, q, n in zip(positions, quats, self._chunk_steps, strict=True):
            d.mocap_pos[0], d.mocap_quat[0] = p, q
            mujoco.mj_step(m, d, n)
        self._step_count += 1
        info = self._info()
        reward = tasks.shaped_reward(info["distance_mm"])
        if self.task == "pick_place":
            reward += float(info["is_success"])
        return self._observation(), reward, False, False, info

    def render(self) -> np.ndarray:
        if self._renderer is None:  # lazily: a parent that rendered makes forked workers hang
            try:
                self._renderer = mujoco.Renderer(self.model, self.obs_height, self.obs_width)
            except Exception as exc:  # noqa: BLE001 - EGL/OSMesa failures surface as many types
                raise RuntimeError(EGL_HINT.format(gl=os.environ.get("MUJOCO_GL"))) from exc
        if self._scene_options is None:
            self._renderer.update_scene(self.data, camera=self._camera_id)
        else:
            hidden = self._step_count >= self.hide_tool_from_step and (
                self.hide_tool_until_step is None or self._step_count < self.hide_tool_until_step
            )
            option = self._scene_options[hidden]
            self._renderer.update_scene(self.data, camera=self._camera_id, scene_option=option)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------------------- public accessors
    def sphere_position(self) -> np.ndarray:
        """Sphere centre (m, base frame)."""
        return self.data.qpos[self._sphere_qpos : self._sphere_qpos + 3].copy()

    def place_position(self) -> np.ndarray:
        """Where the pick-and-place task wants the sphere centre (m, base frame; resting on the mat)."""
        return self._place.copy()

    def tool_tip_pose(self) -> np.ndarray:
        """(7,) tool-tip position (m) and tool orientation quaternion (w, x, y, z), w >= 0."""
        qpos = self.data.qpos[self._tool_qpos : self._tool_qpos + 7]
        return np.concatenate([qpos[:3], canonical_quat(qpos[3:])])

    def gripper_opening(self) -> float:
        """Mean jaw opening in [0, 1] (1 = fully open)."""
        jaw = float(np.mean(self.data.qpos[self._jaw_qpos]))
        return float(np.clip((jaw - C.JAW_CLOSED) / (C.JAW_OPEN - C.JAW_CLOSED), 0.0, 1.0))

    def camera_pose(self) -> dict:
        """Endoscope pose and intrinsics for the observation size, JSON-serialisable. The rotation uses
        OpenCV camera axes (x right, y down, z forward along the optical axis)."""
        t = self._base_from_camera
        return {
            "base_from_camera": t.tolist(),
            "position": t[:3, 3].tolist(),
            "quaternion_wxyz": mat_to_quat(t[:3, :3]).tolist(),
            "intrinsics": self._k.tolist(),
            "image_size": [self.obs_height, self.obs_width],
            "fovy_deg": float(self.model.cam_fovy[self._camera_id]),
        }

    def project_to_image(self, points_base: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel coordinates (u right, v down) of base-frame points and whether each is in front."""
        return project(np.asarray(points_base, dtype=np.float64), self._base_from_camera, self._k)

    # -------------------------------------------------------------------------------------- internals
    def _camera_extrinsics(self) -> np.ndarray:
        t = np.eye(4)
        t[:3, :3] = self.data.cam_xmat[self._camera_id].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
        t[:3, 3] = self.data.cam_xpos[self._camera_id]
        return t

    def _parse_action(self, action) -> tuple[np.ndarray, np.ndarray, float]:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self.action_dim,):
            raise ValueError(f"action must have shape ({self.action_dim},), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        norm = float(np.linalg.norm(a[3:7]))
        if norm < 1e-6:
            raise ValueError(f"action quaternion (w, x, y, z) must be non-zero, got norm {norm:.3g}")
        pos = np.clip(a[:3], C.WORKSPACE_LOW, C.WORKSPACE_HIGH)
        gripper = float(np.clip(a[7], 0.0, 1.0)) if self.action_dim == 8 else 1.0
        return pos, a[3:7] / norm, gripper

    def _observation(self) -> dict:
        return {"pixels": self.render(), "agent_pos": self.tool_tip_pose().astype(np.float32)}

    def _info(self) -> dict:
        tip, sphere = self.tool_tip_pose()[:3], self.sphere_position()
        distance_mm = 1000.0 * float(np.linalg.norm(tip - sphere))
        if distance_mm < self._min_distance_mm:
            self._min_distance_mm, self._steps_to_min = distance_mm, self._step_count
        if self.task == "approach":
            self._success |= self._min_distance_mm <= 1000.0 * C.SUCCESS_RADIUS
        else:
            self._success |= self._placed(sphere)
        u, v, in_front = self.project_to_image(tip)
        in_view = bool(in_front[0] and 0 <= u[0] < self.obs_width and 0 <= v[0] < self.obs_height)
        return {
            "distance_mm": distance_mm,
            "min_distance_mm": self._min_distance_mm,
            "steps_to_min_distance": self._steps_to_min,
            "is_success": bool(self._success),
            "initial_area": self.initial_area,
            "tool_in_view": in_view,
        }

    def _placed(self, sphere: np.ndarray) -> bool:
        """Sphere resting at the place location, gripper open and no jaw touching it."""
        if np.linalg.norm(sphere[:2] - self._place[:2]) > C.PLACE_TOLERANCE or self._gripper < 0.5:
            return False
        if sphere[2] > C.SPHERE_REST_Z + 0.003:
            return False
        geoms = self.data.contact.geom[: self.data.ncon]
        touching = np.isin(geoms, self._jaw_geoms).any(axis=1) & (geoms == self._sphere_geom).any(axis=1)
        return not touching.any()
