"""Named numbers of the forceps scene.

Frames: the robot base frame *is* the MuJoCo world frame (metres, z up). The red mat's top surface is the
plane z = 0, centred on the origin; image right is world +x and the top of the endoscope image is the far
side of the mat (world +y). The right-hand manipulator enters from the +x (image-right) side.
"""

import numpy as np

# Control.
PHYSICS_TIMESTEP = 0.002  # s; must match <option timestep> in assets/forceps_scene.xml
CONTROL_FPS = 18.0  # Hz, the paper's recording rate
N_INTERP_CHUNKS = 7  # mocap target updates per control period (linear/slerp), physics steps in between

# Workspace box the commanded tool tip is clipped to (m). Larger than the camera view on purpose: a
# policy can drive the tool out of sight (the paper's failure mode in areas III and IV).
WORKSPACE_LOW = np.array([-0.12, -0.10, 0.005])
WORKSPACE_HIGH = np.array([0.12, 0.12, 0.15])
MAX_STEP_TRANSLATION = 0.04  # m per control step; larger target jumps are shortened (weld stability)
MAX_STEP_ROTATION = np.deg2rad(30.0)  # rad per control step

# Scene geometry.
MAT_HALF_SIZE = 0.08  # m; the mat is 0.16 x 0.16 m
SPHERE_RADIUS = 0.010  # m; the paper's 20 mm silicone sphere
SPHERE_REST_Z = SPHERE_RADIUS

# Gripper: each jaw slides along the tool's local x axis; 0 = touching, JAW_OPEN = fully open.
JAW_OPEN = 0.014  # m per jaw
JAW_CLOSED = 0.003  # m per jaw: the sphere stops the jaws before this, so they squeeze it

# Endoscope camera (fixed). MuJoCo camera axes: x right, -z along the optical axis.
CAMERA_NAME = "endoscope"
CAMERA_POS = np.array([0.0, -0.13, 0.15])
CAMERA_TARGET = np.array([0.0, 0.005, 0.0])
CAMERA_FOVY_DEG = 44.0

# Initial target areas (paper Fig. 4): image points (u, v as fractions of width/height) un-projected onto
# the plane z = SPHERE_RADIUS. I = centre, II top-left, III top-right, IV bottom-right, V bottom-left.
AREA_IMAGE_POINTS = {
    "I": (0.50, 0.50),
    "II": (0.27, 0.30),
    "III": (0.73, 0.30),
    "IV": (0.73, 0.72),
    "V": (0.27, 0.72),
}
AREA_NAMES = tuple(AREA_IMAGE_POINTS)
AREA_HALF_SIZE = 0.007  # m; the sphere is sampled uniformly within +-7 mm of the area centre

# Tool start pose: tip raised above the mat, in view; sampled per reset.
TOOL_START_POS = np.array([0.005, -0.01, 0.045])
TOOL_START_POS_RANGE = np.array([0.015, 0.012, 0.010])  # +- uniform
TOOL_START_ROT_RANGE = np.deg2rad(5.0)  # rad, +- about a random axis
# Shaft direction (from the tip towards the robot): right, slightly back, up (about 31 deg from vertical).
TOOL_SHAFT_DIR = np.array([0.50, 0.15, 0.85])

# Task.
SUCCESS_RADIUS = 0.010  # m; approach success: tip within 10 mm of the sphere centre
REWARD_DISTANCE_SCALE_MM = 100.0  # reward = max(0, 1 - distance_mm / 100)
PLACE_TOLERANCE = 0.015  # m; sphere centre within this (xy) of the place location counts as placed
PLACE_MIN_SEPARATION = 0.040  # m from the sphere's start
PLACE_HALF_RANGE = 0.055  # m; place locations are sampled in |x|, |y| <= this (on the mat, in view)
