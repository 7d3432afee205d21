"""The MuJoCo model (MJCF text), generated from a Platform and its camera rig.

Nothing here is hand-copied: every length, joint and camera comes from the Platform.

Structure: six legs, each a ball joint at its lower joint, a body rotated so its z is the leg's
home direction, a slide joint (the prismatic actuator, whose position *is* the extension Lb_i)
and a site at the leg's upper joint centre. The top plate is a free body; the kinematic loop is
closed by ``connect`` equality constraints between each leg's top site and its upper joint site
on the plate. Position actuators drive the slides. Contacts are off (they play no part here).
"""

from __future__ import annotations

import numpy as np

from stewart_vision.camera.model import MUJOCO_TO_OPTICAL
from stewart_vision.camera.rig import camera_fovy, nominal_camera_poses
from stewart_vision.geometry.platform import (LEG_NAMES, LEG_TO_UPPER_JOINT, Platform,
                                              UPPER_JOINT_NAMES)
from stewart_vision.geometry.pose import matrix_to_quaternion, rotation_vector_to_matrix

# Marker squares are 2 um thick boxes on the plate: thin enough that their sides are invisible
# (< 0.01 px), thick enough for the depth buffer to keep the top face in front of the plate.
MARKER_THICKNESS_M = 2e-6
TIMESTEP_S = 0.001


def mjcf_vector(v) -> str:
    """MJCF attribute text of a vector (12 significant digits)."""
    return ' '.join(f'{float(x):.12g}' for x in np.ravel(v))


def _mj_quat(rotation: np.ndarray) -> str:
    """MuJoCo quaternion text (w x y z) of a rotation matrix."""
    x, y, z, w = matrix_to_quaternion(rotation)
    return mjcf_vector([w, x, y, z])


def rotation_z_to(direction: np.ndarray) -> np.ndarray:
    """Smallest rotation taking +z to the unit vector ``direction``."""
    u = np.asarray(direction, dtype=float)
    u = u / np.linalg.norm(u)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, u)
    s, c = np.linalg.norm(axis), float(z @ u)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    return rotation_vector_to_matrix(axis / s * np.arctan2(s, c))


def home_leg_directions(platform: Platform) -> np.ndarray:
    """(6, 3) unit vectors from each lower joint to its upper joint at the home pose."""
    upper = platform.home_pose.transform(platform.upper_joints_per_leg)
    legs = upper - platform.lower_joints_base
    return legs / np.linalg.norm(legs, axis=1, keepdims=True)


def build_mjcf(platform: Platform, width: int, height: int, supersample: int = 1,
               actuator_kp: float = 4000.0) -> str:
    """MJCF text of the platform with cameras rendering width x height (times supersample).

    Args:
        width, height: image size the cameras are for; fovy is chosen for this aspect ratio.
        supersample: the offscreen buffer is made large enough for renders this many times
            larger (the camera backend averages them down to emulate pixel-area integration).
    """
    if width <= 0 or height <= 0 or supersample < 1:
        raise ValueError('build_mjcf needs width, height > 0 and supersample >= 1')
    fovy_deg = np.degrees(camera_fovy(platform, width, height))
    lo, hi = platform.stroke_m
    mr, pr = mjcf_vector(platform.marker_rgb), mjcf_vector(platform.plate_rgb)
    plate_top = platform.marker_height_m - MARKER_THICKNESS_M
    directions = home_leg_directions(platform)
    base_radius = np.max(np.linalg.norm(platform.lower_joints_base[:, :2], axis=1)) + 0.05
    legs = []
    for i, name in enumerate(LEG_NAMES):
        housing = platform.lower_joint_height_m[i] + platform.motor_min_length_m[i]
        offset = platform.leg_offsets_m[i]
        legs.append(f'''
    <body name="{name}_lower" pos="{mjcf_vector(platform.lower_joints_base[i])}"
          quat="{_mj_quat(rotation_z_to(directions[i]))}">
      <joint name="{name}_base" type="ball" damping="0.05" armature="0.001"/>
      <geom type="capsule" fromto="0 0 0 0 0 {housing:.9g}" size="0.012" mass="0.3"
            material="leg"/>
      <body name="{name}_rod">
        <joint name="{name}" type="slide" axis="0 0 1" range="{lo:.9g} {hi:.9g}" damping="40"
               armature="0.01"/>
        <geom type="capsule" fromto="0 0 {housing * 0.6:.9g} 0 0 {offset:.9g}" size="0.007"
              mass="0.1" material="rod"/>
        <site name="{name}_top" pos="0 0 {offset:.12g}" size="0.004"/>
      </body>
    </body>''')
    joints = ''.join(
        f'\n      <site name="joint_{n}" pos="{mjcf_vector(j)}" size="0.006"/>'
        for n, j in zip(UPPER_JOINT_NAMES, platform.upper_joints_plate))
    markers = ''.join(
        f'\n      <geom name="marker_{n}" type="box" material="marker" '
        f'pos="{mjcf_vector(c - [0, 0, MARKER_THICKNESS_M / 2])}" quat="{_mj_quat(r)}" '
        f'size="{platform.marker_side_m / 2:.12g} {platform.marker_side_m / 2:.12g} '
        f'{MARKER_THICKNESS_M / 2:.12g}" mass="0"/>'
        for n, c, r in zip(UPPER_JOINT_NAMES, platform.marker_centres_plate(),
                           platform.marker_rotations_plate()))
    cameras = ''.join(
        f'\n    <camera name="{name}" pos="{mjcf_vector(pose.position)}" '
        f'quat="{_mj_quat(pose.rotation @ MUJOCO_TO_OPTICAL)}" fovy="{fovy_deg:.12g}"/>'
        for name, pose in nominal_camera_poses(platform).items())
    equalities = ''.join(
        f'\n    <connect name="{name}_loop" site1="{name}_top" '
        f'site2="joint_{UPPER_JOINT_NAMES[LEG_TO_UPPER_JOINT[i]]}" '
        f'solref="0.002 1" solimp="0.9999 0.9999 0.0001"/>'
        for i, name in enumerate(LEG_NAMES))
    actuators = ''.join(
        f'\n    <position name="{name}" joint="{name}" kp="{actuator_kp:.9g}" '
        f'ctrlrange="{lo:.9g} {hi:.9g}"/>' for name in LEG_NAMES)
    return f'''<mujoco model="stewart_platform">
  <compiler angle="radian"/>
  <option timestep="{TIMESTEP_S}" integrator="implicitfast" solver="Newton" iterations="200"
          tolerance="1e-12" ls_tolerance="1e-6">
    <flag contact="disable"/>
  </option>
  <visual>
    <global offwidth="{width * supersample}" offheight="{height * supersample}"/>
    <quality offsamples="4"/>
    <map znear="0.05" zfar="10"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.25 0.25 0.25" specular="0 0 0"/>
  </visual>
  <statistic extent="1" center="0 0 {platform.home_height_m:.9g}"/>
  <asset>
    <material name="marker" rgba="{mr} 1" specular="0" shininess="0" reflectance="0"/>
    <material name="plate" rgba="{pr} 1" specular="0" shininess="0" reflectance="0"/>
    <material name="base" rgba="0.3 0.32 0.35 1" specular="0" shininess="0"/>
    <material name="leg" rgba="0.2 0.2 0.22 1" specular="0.2"/>
    <material name="rod" rgba="0.75 0.75 0.78 1" specular="0.3"/>
  </asset>
  <worldbody>
    <light name="sun" directional="true" pos="0 0 2" dir="0.2 0.1 -1" diffuse="0.4 0.4 0.4"
           specular="0 0 0" castshadow="false"/>
    <geom name="base" type="cylinder" pos="0 0 -0.01" size="{base_radius:.9g} 0.01"
          material="base"/>{''.join(legs)}
    <body name="plate" pos="{mjcf_vector(platform.home_pose.position)}">
      <freejoint name="plate"/>
      <geom name="plate" type="cylinder" pos="0 0 {plate_top - 0.005:.12g}"
            size="{platform.plate_radius_m:.9g} 0.005" mass="{platform.plate_mass_kg:.9g}"
            material="plate"/>{joints}{markers}
    </body>{cameras}
  </worldbody>
  <equality>{equalities}
  </equality>
  <actuator>{actuators}
  </actuator>
</mujoco>
'''
