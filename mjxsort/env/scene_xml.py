"""Builds the MuJoCo model (MJCF) of the bin-sorting table from an EnvConfig.

Collision bits: table and walls (contype 2, conaffinity 2) touch objects (contype 1, conaffinity 3);
the pusher finger (contype 0, conaffinity 1) touches objects only, since a mocap geom touching the
table breaks the MJX solve. Goal lines collide with nothing. Geom groups select what the heightmap
rays see: 0 table and lines, 1 objects, 3 walls, 4 pusher; rays use groups 0 and 1.
"""

from __future__ import annotations

import mujoco
import numpy as np

from mjxsort.env.config import EnvConfig

GROUP_TABLE, GROUP_OBJECTS, GROUP_WALLS, GROUP_PUSHER = 0, 1, 3, 4
RAY_GEOM_GROUPS = (1, 1, 0, 0, 0, 0)  # rays see the table, goal lines and objects only

CUBE, CUBOID = 0, 1
GREEN = "0.1 0.7 0.2 1"
RED = "0.8 0.15 0.1 1"


def object_types(config: EnvConfig) -> np.ndarray:
  """Type of each object slot: cubes first, then cuboids."""
  return np.array([CUBE] * config.n_cubes + [CUBOID] * config.n_cuboids, dtype=np.int32)


def object_half_sizes(config: EnvConfig) -> np.ndarray:
  """(n_objects, 3) half extents of each object slot."""
  cube = np.full(3, config.cube_size / 2)
  cuboid = np.asarray(config.cuboid_size) / 2
  return np.stack([cube if t == CUBE else cuboid for t in object_types(config)]).astype(np.float32)


def scene_xml(config: EnvConfig) -> str:
  h = config.half_size
  g = config.goal_boundary
  lw, lh = config.goal_line_visible_width / 2, config.goal_line_height / 2
  fw, fh = config.finger_width / 2, config.finger_height / 2
  objects = []
  for i, (kind, half) in enumerate(zip(object_types(config), object_half_sizes(config))):
    name = f"cube{i}" if kind == CUBE else f"cuboid{i - config.n_cubes}"
    rgba = GREEN if kind == CUBE else RED
    # Slots start parked high above the table, spaced so that they never touch (see park_pose).
    objects.append(f"""
    <body name="{name}" pos="0 0 {2.0 + 0.3 * i}">
      <freejoint/>
      <geom name="{name}" type="box" size="{half[0]} {half[1]} {half[2]}" rgba="{rgba}"
            density="{config.object_density}" friction="{config.object_friction} 0.005 0.0001"
            contype="1" conaffinity="3" group="{GROUP_OBJECTS}"/>
    </body>""")
  return f"""
<mujoco model="mjxsort_bin_sorting">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{config.timestep}" iterations="{config.solver_iterations}"
          ls_iterations="{config.ls_iterations}">
    <flag eulerdamp="disable"/>
  </option>
  <visual><global offwidth="640" offheight="480"/></visual>
  <asset>
    <!-- mjx.ray needs at least one material in the model -->
    <material name="table" rgba="0.75 0.75 0.75 1"/>
  </asset>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true"/>
    <camera name="top" pos="0 0 0.8" xyaxes="1 0 0 0 1 0"/>
    <camera name="oblique" pos="0 -0.55 0.55" xyaxes="1 0 0 0 0.7 0.7"/>
    <geom name="table" type="plane" size="{h} {h} 0.01" material="table"
          contype="2" conaffinity="2" group="{GROUP_TABLE}"/>
    <geom name="wall_left" type="plane" pos="{-h} 0 0" zaxis="1 0 0" size="0.1 {h} 0.01"
          rgba="0.5 0.5 0.5 0.3" contype="2" conaffinity="2" group="{GROUP_WALLS}"/>
    <geom name="wall_right" type="plane" pos="{h} 0 0" zaxis="-1 0 0" size="0.1 {h} 0.01"
          rgba="0.5 0.5 0.5 0.3" contype="2" conaffinity="2" group="{GROUP_WALLS}"/>
    <geom name="wall_front" type="plane" pos="0 {-h} 0" zaxis="0 1 0" size="{h} 0.1 0.01"
          rgba="0.5 0.5 0.5 0.3" contype="2" conaffinity="2" group="{GROUP_WALLS}"/>
    <geom name="wall_back" type="plane" pos="0 {h} 0" zaxis="0 -1 0" size="{h} 0.1 0.01"
          rgba="0.5 0.5 0.5 0.3" contype="2" conaffinity="2" group="{GROUP_WALLS}"/>
    <geom name="goal_line_left" type="box" pos="{-g} 0 {lh}" size="{lw} {h} {lh}"
          rgba="0.95 0.85 0.1 1" contype="0" conaffinity="0" group="{GROUP_TABLE}"/>
    <geom name="goal_line_right" type="box" pos="{g} 0 {lh}" size="{lw} {h} {lh}"
          rgba="0.1 0.3 0.95 1" contype="0" conaffinity="0" group="{GROUP_TABLE}"/>
    {''.join(objects)}
    <body name="pusher" mocap="true" pos="0 0 1.0">
      <geom name="pusher" type="box" size="{fw} {fw} {fh}" rgba="0.2 0.2 0.2 1"
            contype="0" conaffinity="1" group="{GROUP_PUSHER}"/>
    </body>
  </worldbody>
</mujoco>
"""


def park_positions(config: EnvConfig) -> np.ndarray:
  """(n_objects, 3) parking positions: above the table inside the walls (planes are half-spaces,
  so anything outside the walls or below the table would be in contact), 0.3 m apart."""
  z = 2.0 + 0.3 * np.arange(config.n_objects)
  return np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1).astype(np.float32)


PUSHER_PARK = np.array([0.0, 0.0, 1.0], dtype=np.float32)


def build_model(config: EnvConfig) -> mujoco.MjModel:
  return mujoco.MjModel.from_xml_string(scene_xml(config))
