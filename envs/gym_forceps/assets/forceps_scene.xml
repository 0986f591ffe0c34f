<!--
  Forceps approach / pick-and-place scene.

  Frames: the robot base frame is the MuJoCo world frame (metres, z up). The red mat's top surface is z = 0.
  The tool body's origin is the tool tip (the point between the jaw tips, site "tool_tip"); its local +z axis
  runs up the shaft towards the robot and the jaws open along its local x axis. The tool is a dynamic body
  (gravity-compensated) welded to the mocap body "tool_target", which the env moves.

  The camera pose, the tool's start pose and all distractor slots are set from constants.py / tasks.py at
  run time; the values written here are only the defaults the model compiles with.
-->
<mujoco model="forceps_scene">
  <compiler angle="radian" autolimits="true"/>
  <!-- Contact settings that let a position-controlled two-jaw gripper hold a light sphere (notes/mujoco.md). -->
  <option timestep="0.002" cone="elliptic" impratio="10" noslip_iterations="3" gravity="0 0 -9.81"/>

  <visual>
    <!-- Small shadow map and no anti-aliasing: rendering dominates the cost of a step. -->
    <quality shadowsize="512" offsamples="0"/>
    <headlight active="0" ambient="0 0 0" diffuse="0 0 0" specular="0 0 0"/>
    <map znear="0.01" zfar="5"/>
    <global offwidth="640" offheight="480"/>
  </visual>

  <asset>
    <material name="mat" rgba="0.62 0.07 0.07 1" specular="0.5" shininess="0.6"/>
    <material name="drape" rgba="0.12 0.28 0.26 1" specular="0.1" shininess="0.1"/>
    <material name="sphere" rgba="0.96 0.93 0.74 1" specular="0.5" shininess="0.5"/>
    <material name="steel" rgba="0.72 0.74 0.78 1" specular="0.9" shininess="0.9"/>
    <material name="jaw" rgba="0.55 0.57 0.6 1" specular="0.8" shininess="0.8"/>
    <material name="blood" rgba="0.28 0.01 0.02 1" specular="0.9" shininess="0.9"/>
    <material name="glare" rgba="1 1 1 1" emission="1" specular="1"/>
  </asset>

  <default>
    <geom condim="4" friction="1.2 0.02 0.001" solref="0.004 1"/>
    <default class="visual_only">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
    <!-- Spare slots for distractors, hidden below the floor (alpha 0) until a reset randomises them. -->
    <default class="distractor">
      <geom contype="0" conaffinity="0" group="2" pos="0 0 -1"/>
    </default>
  </default>

  <worldbody>
    <!-- Key light: casts the tool's shadow on the mat. -->
    <light name="key" mode="fixed" pos="0.06 0.04 0.40" dir="-0.15 -0.1 -1" cutoff="40" exponent="4"
           diffuse="0.75 0.75 0.72" specular="0.4 0.4 0.4" ambient="0.15 0.15 0.15" castshadow="true"/>
    <!-- Endoscope light next to the lens: gives the glare / specular highlights seen in endoscopy. -->
    <light name="scope" mode="fixed" pos="0.0 -0.13 0.15" dir="0 0.74 -0.67" cutoff="50" exponent="2"
           diffuse="0.35 0.35 0.35" specular="0.5 0.5 0.5" castshadow="false"/>
    <!-- Extra lights for the "strong" distractor level (dark otherwise). -->
    <light name="extra0" mode="fixed" pos="-0.1 0.1 0.3" dir="0.3 -0.3 -1" cutoff="35" diffuse="0 0 0"
           specular="0 0 0" castshadow="false"/>
    <light name="extra1" mode="fixed" pos="0.1 -0.05 0.3" dir="-0.3 0.1 -1" cutoff="35" diffuse="0 0 0"
           specular="0 0 0" castshadow="false"/>

    <camera name="endoscope" mode="fixed" pos="0 -0.13 0.15" xyaxes="1 0 0 0 0.743 0.669" fovy="44"/>

    <geom name="floor" type="plane" size="0.5 0.5 0.01" pos="0 0 -0.004" material="drape"/>
    <geom name="mat" type="box" size="0.08 0.08 0.002" pos="0 0 -0.002" material="mat"/>

    <body name="sphere" pos="0 0 0.01">
      <freejoint name="sphere"/>
      <!-- Rolling friction (condim 6; a contact takes the larger of its two geoms' values): a silicone sphere
           on a soft mat stops within about 2 cm of a push. Without it a nudge sent the sphere metres away.
           Soft contacts (solref time constant 0.03 s, and solmix so this geom's solref governs every contact it
           is in): with the scene's stiff 0.004 s default, a jaw pinching the sphere against the mat resolved
           the overlap within a few substeps and shot the sphere off at up to 1.1 m/s while the tool was
           still (5 of 300 evaluation trials; it then lay up to 16 cm away). Now it is pushed out at the
           speed of the tool, rests 0.6 mm deep in the mat and is still held through lift and carry. -->
      <geom name="sphere" type="sphere" size="0.010" mass="0.0046" material="sphere" condim="6"
            friction="1.2 0.02 0.005" solref="0.03 1" solmix="1000"/>
    </body>

    <body name="tool_target" mocap="true" pos="0 0 0.06" quat="0.772 -0.218 0.162 -0.574"/>

    <body name="tool" pos="0 0 0.06" quat="0.772 -0.218 0.162 -0.574" gravcomp="1">
      <freejoint name="tool"/>
      <site name="tool_tip" size="0.001" rgba="0 1 0 0"/>
      <geom name="clevis" type="box" size="0.006 0.004 0.003" pos="0 0 0.021" material="steel" mass="0.01"/>
      <geom name="shaft" type="capsule" fromto="0 0 0.024 0 0 0.30" size="0.004" material="steel" mass="0.03"/>
      <body name="jaw_left" gravcomp="1">
        <joint name="jaw_left" type="slide" axis="1 0 0" range="0 0.02" damping="0.5"/>
        <geom name="jaw_left" type="box" size="0.0015 0.005 0.009" pos="0.0015 0 0.009" material="jaw"
              mass="0.002"/>
      </body>
      <body name="jaw_right" gravcomp="1">
        <joint name="jaw_right" type="slide" axis="-1 0 0" range="0 0.02" damping="0.5"/>
        <geom name="jaw_right" type="box" size="0.0015 0.005 0.009" pos="-0.0015 0 0.009" material="jaw"
              mass="0.002"/>
      </body>
    </body>

    <!-- Distractor slots ("strong" level). Blood-like patches and glare spots lie on the mat. -->
    <geom name="blood0" class="distractor" type="ellipsoid" size="0.012 0.008 0.0003" rgba="0.30 0.01 0.02 0" material="blood"/>
    <geom name="blood1" class="distractor" type="ellipsoid" size="0.012 0.008 0.0003" rgba="0.30 0.01 0.02 0" material="blood"/>
    <geom name="blood2" class="distractor" type="ellipsoid" size="0.012 0.008 0.0003" rgba="0.30 0.01 0.02 0" material="blood"/>
    <geom name="blood3" class="distractor" type="ellipsoid" size="0.012 0.008 0.0003" rgba="0.30 0.01 0.02 0" material="blood"/>
    <geom name="glare0" class="distractor" type="ellipsoid" size="0.004 0.003 0.0002" rgba="1 1 0.97 0" material="glare"/>
    <geom name="glare1" class="distractor" type="ellipsoid" size="0.004 0.003 0.0002" rgba="1 1 0.97 0" material="glare"/>
    <geom name="glare2" class="distractor" type="ellipsoid" size="0.004 0.003 0.0002" rgba="1 1 0.97 0" material="glare"/>
    <!-- Objects on the mat: gauze, a second instrument, a clip. -->
    <geom name="object0" class="distractor" type="box" size="0.012 0.009 0.002" rgba="0.92 0.92 0.9 0"/>
    <geom name="object1" class="distractor" type="capsule" size="0.003 0.025" euler="0 1.5708 0.6"
          rgba="0.7 0.72 0.75 0" material="steel"/>
    <geom name="object2" class="distractor" type="cylinder" size="0.005 0.003" rgba="0.2 0.3 0.8 0"/>
    <!-- Occluders above the scene, out of view: extra shadows on the mat. -->
    <geom name="occluder0" class="distractor" type="box" size="0.006 0.016 0.002" rgba="0.2 0.2 0.2 0"/>
    <geom name="occluder1" class="distractor" type="box" size="0.014 0.004 0.002" rgba="0.2 0.2 0.2 0"/>
  </worldbody>

  <equality>
    <weld name="tool_weld" body1="tool_target" body2="tool" relpose="0 0 0 1 0 0 0" solref="0.004 1"/>
  </equality>

  <actuator>
    <position name="jaw_left" joint="jaw_left" kp="60" ctrlrange="0 0.02"/>
    <position name="jaw_right" joint="jaw_right" kp="60" ctrlrange="0 0.02"/>
  </actuator>
</mujoco>
