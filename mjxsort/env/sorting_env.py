"""The bin-sorting environment: pure functions of explicit state, jittable and vmappable.

API in the style of MuJoCo Playground: `reset(key) -> State`, `reset_to(spec) -> State`,
`step(state, action) -> State`. An action is an int32 array (rotation, row, col).
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from mjxsort.env import heightmap as hm
from mjxsort.env import solver_loops
from mjxsort.env.config import EnvConfig
from mjxsort.env.scene_xml import CUBE, PUSHER_PARK, build_model, object_half_sizes, object_types, park_positions


@struct.dataclass
class SceneSpec:
  """An initial arrangement. Inactive slots are parked (not in the scene)."""
  pos: jax.Array     # (n_objects, 3) float32; z may be NaN = resting on the table
  yaw: jax.Array     # (n_objects,) float32
  active: jax.Array  # (n_objects,) bool


@struct.dataclass
class State:
  data: mjx.Data
  obs: jax.Array              # (H, W) float32 heights above the table in metres
  geom_map: jax.Array         # (H, W) int32 geom id hit by each pixel's ray, -1 = none
  active: jax.Array           # (n_objects,) bool: object still in the scene
  reward: jax.Array           # () float32 reward of the last transition
  terminal: jax.Array         # () bool: no objects left
  truncated: jax.Array        # () bool: episode cut off by the step or no-change limit
  step_count: jax.Array       # () int32 pushes in this episode
  no_change_count: jax.Array  # () int32 consecutive pushes without change
  sorted_count: jax.Array     # () int32 objects sorted by pushes in this episode
  metrics: dict[str, jax.Array]
  info: dict[str, Any]


def _yaw_quat(yaw):
  return jnp.stack([jnp.cos(yaw / 2), jnp.zeros_like(yaw), jnp.zeros_like(yaw), jnp.sin(yaw / 2)], -1)


class BinSortEnv:
  """Push-sorting of green cubes (left goal) and red cuboids (right goal)."""

  def __init__(self, config: EnvConfig = EnvConfig()):
    self.config = config
    self.mj_model: mujoco.MjModel = build_model(config)
    self.model: mjx.Model = mjx.put_model(self.mj_model)
    c = config
    self.object_types = object_types(c)
    self.half_sizes = object_half_sizes(c)
    self.park = park_positions(c)
    self.body_ids = np.array([self.mj_model.geom_bodyid[mujoco.mj_name2id(
        self.mj_model, mujoco.mjtObj.mjOBJ_GEOM, self._geom_name(i))] for i in range(c.n_objects)])
    self.object_geom_ids = np.array([mujoco.mj_name2id(
        self.mj_model, mujoco.mjtObj.mjOBJ_GEOM, self._geom_name(i)) for i in range(c.n_objects)])
    self.body_weights = (self.mj_model.body_mass[self.body_ids] * -self.mj_model.opt.gravity[2]
                         ).astype(np.float32)
    self._trajectory = self._pusher_schedule()

  def _geom_name(self, i):
    c = self.config
    return f"cube{i}" if i < c.n_cubes else f"cuboid{i - c.n_cubes}"

  # --- object state helpers ----------------------------------------------------------------------
  def object_positions(self, data: mjx.Data) -> jax.Array:
    return data.qpos.reshape(self.config.n_objects, 7)[:, :3]

  def in_own_goal(self, positions: jax.Array) -> jax.Array:
    g = self.config.goal_boundary
    x = positions[..., 0]
    return jnp.where(jnp.asarray(self.object_types) == CUBE, x < -g, x > g)

  def _park_inactive(self, data: mjx.Data, active: jax.Array) -> mjx.Data:
    """Puts inactive objects at their parking pose, at rest, with gravity compensated so that
    they neither move nor touch anything while the active objects are simulated."""
    n = self.config.n_objects
    qpos = data.qpos.reshape(n, 7)
    parked = jnp.concatenate([jnp.asarray(self.park), jnp.tile(jnp.array([1.0, 0, 0, 0]), (n, 1))], 1)
    qpos = jnp.where(active[:, None], qpos, parked)
    qvel = jnp.where(active[:, None], data.qvel.reshape(n, 6), 0.0)
    lift = jnp.where(active, 0.0, jnp.asarray(self.body_weights))
    xfrc = data.xfrc_applied.at[self.body_ids, 2].set(lift)
    return data.replace(qpos=qpos.reshape(-1), qvel=qvel.reshape(-1), xfrc_applied=xfrc)

  def _observe(self, data: mjx.Data):
    data = mjx.kinematics(self.model, data)
    return data, *hm.cast_heightmap(self.config, self.model, data)

  @property
  def masked_solver(self) -> bool:
    """EnvConfig.solver_without_control_flow, None resolved by JAX's default backend."""
    return solver_loops.masked_solver_for(self.config.solver_without_control_flow, jax.default_backend())

  def _physics_step(self, data: mjx.Data) -> mjx.Data:
    if self.masked_solver:
      with solver_loops.without_control_flow(self.config.solver_iterations):
        return mjx.step(self.model, data)
    return mjx.step(self.model, data)

  def _settle(self, data: mjx.Data, n_steps: int) -> mjx.Data:
    data = data.replace(mocap_pos=jnp.asarray(PUSHER_PARK)[None])
    def body(d, _):
      return self._physics_step(d), None
    return jax.lax.scan(body, data, None, length=n_steps)[0]

  # --- reset -------------------------------------------------------------------------------------
  def sample_scene(self, key: jax.Array) -> SceneSpec:
    """Training scene: every slot at a uniform position in the centre region, uniform yaw."""
    c = self.config
    kx, ky, kyaw = jax.random.split(key, 3)
    sx, sy = c.spawn_region
    x = jax.random.uniform(kx, (c.n_objects,), minval=-sx / 2, maxval=sx / 2)
    y = jax.random.uniform(ky, (c.n_objects,), minval=-sy / 2, maxval=sy / 2)
    yaw = jax.random.uniform(kyaw, (c.n_objects,), maxval=2 * math.pi)
    pos = jnp.stack([x, y, jnp.full_like(x, jnp.nan)], 1)
    return SceneSpec(pos=pos, yaw=yaw, active=jnp.ones(c.n_objects, bool))

  def reset(self, key: jax.Array) -> State:
    key, scene_key = jax.random.split(key)
    return self.reset_to(self.sample_scene(scene_key), key)

  def reset_to(self, spec: SceneSpec, key: jax.Array | None = None) -> State:
    """Drops the objects of `spec` (unspecified heights: resting, staggered by slot so that
    overlapping placements fall onto each other), lets them settle, and removes objects that
    start inside their own goal region."""
    c = self.config
    if key is None:
      key = jax.random.PRNGKey(0)
    rest_z = jnp.asarray(self.half_sizes[:, 2]) + 0.002 + 0.045 * jnp.arange(c.n_objects)
    z = jnp.where(jnp.isnan(spec.pos[:, 2]), rest_z, spec.pos[:, 2])
    qpos = jnp.concatenate([spec.pos[:, :2], z[:, None], _yaw_quat(spec.yaw)], 1)
    data = mjx.make_data(self.model)
    data = data.replace(qpos=qpos.reshape(-1).astype(jnp.float32))
    active = jnp.asarray(spec.active, bool)
    data = self._park_inactive(data, active)
    data = self._settle(data, c.reset_settle_steps)
    active = active & ~self.in_own_goal(self.object_positions(data))
    data = self._park_inactive(data, active)
    data, obs, geom_map = self._observe(data)
    zero_i = jnp.zeros((), jnp.int32)
    terminal = ~jnp.any(active)
    return State(
        data=data, obs=obs, geom_map=geom_map, active=active,
        reward=jnp.zeros((), jnp.float32), terminal=terminal, truncated=jnp.zeros((), bool),
        step_count=zero_i, no_change_count=zero_i, sorted_count=zero_i,
        metrics=dict(changed=jnp.ones((), bool), changed_pixels=zero_i, newly_sorted=zero_i),
        info=dict(rng=key))

  # --- push --------------------------------------------------------------------------------------
  def _pusher_schedule(self):
    """Per physics step: fraction of the straight move done, fraction of the way up (0 = at push
    height, 1 = approach height), and whether the finger is parked away from the scene."""
    c = self.config
    along, up, parked = [], [], []
    for j in range(c.descend_steps):
      along.append(0.0); up.append(1.0 - (j + 1) / c.descend_steps); parked.append(False)
    for j in range(c.push_steps):
      along.append((j + 1) / c.push_steps); up.append(0.0); parked.append(False)
    for j in range(c.lift_steps):
      along.append(1.0); up.append((j + 1) / c.lift_steps); parked.append(False)
    for _ in range(c.settle_steps):
      along.append(1.0); up.append(1.0); parked.append(True)
    return (np.array(along, np.float32), np.array(up, np.float32), np.array(parked))

  def push_geometry(self, obs: jax.Array, action: jax.Array):
    """Start (x, y), clipped end (x, y) and finger bottom height of a push action."""
    c = self.config
    r, row, col = action[0], action[1], action[2]
    angle = r.astype(jnp.float32) * (2 * math.pi / c.n_rotations)
    direction = jnp.stack([jnp.cos(angle), jnp.sin(angle)])
    x, y = hm.pixel_to_world(c, row.astype(jnp.float32), col.astype(jnp.float32))
    limit = c.half_size - c.finger_width / 2 - c.wall_margin
    start = jnp.clip(jnp.stack([x, y]), -limit, limit)
    end = jnp.clip(start + c.push_length * direction, -limit, limit)
    # the window is taken where the finger comes down: at a pixel near a wall that is the clipped
    # start, up to 1 cm from the pixel itself
    start_row, start_col = hm.world_to_pixel_jnp(c, start[0], start[1])
    bottom = hm.push_height(c, obs, start_row, start_col) + c.push_clearance
    return start, end, bottom

  def _simulate_push(self, data, start, end, bottom):
    c = self.config
    along, up, parked = (jnp.asarray(a) for a in self._trajectory)
    top = jnp.maximum(c.approach_height, bottom + 0.02)
    half_h = c.finger_height / 2

    def body(d, xs):
      a, u, p = xs
      xy = start + a * (end - start)
      z = bottom + u * (top - bottom) + half_h
      pos = jnp.where(p, jnp.asarray(PUSHER_PARK), jnp.concatenate([xy, z[None]]))
      d = d.replace(mocap_pos=pos[None])
      return self._physics_step(d), None

    return jax.lax.scan(body, data, (along, up, parked))[0]

  def check_action(self, action) -> None:
    """Raises ValueError for an action outside (0..K-1, 0..H-1, 0..W-1)."""
    c = self.config
    a = np.asarray(action)
    if a.shape != (3,) or not np.issubdtype(a.dtype, np.integer):
      raise ValueError(f"action must be 3 integers (rotation, row, col), got {a!r}")
    limits = (c.n_rotations, c.heightmap_size, c.heightmap_size)
    for name, value, n in zip(("rotation", "row", "col"), a, limits):
      if not 0 <= value < n:
        raise ValueError(f"action {name} {int(value)} out of range 0..{n - 1}")

  def step(self, state: State, action) -> State:
    """One push: come down, push 5 cm, lift, settle; remove sorted objects; observe; reward."""
    if not isinstance(action, jax.core.Tracer):
      self.check_action(action)
    c = self.config
    action = jnp.asarray(action, jnp.int32)
    action = jnp.clip(action, 0, jnp.array([c.n_rotations - 1, c.heightmap_size - 1, c.heightmap_size - 1]))
    start, end, bottom = self.push_geometry(state.obs, action)
    with jax.named_scope("physics"):
      data = self._simulate_push(state.data, start, end, bottom)
    newly = state.active & self.in_own_goal(self.object_positions(data))
    active = state.active & ~newly
    data = self._park_inactive(data, active)
    with jax.named_scope("heightmap"):
      data, obs, geom_map = self._observe(data)
    n_changed = hm.changed_pixels(c, state.obs, obs)
    changed = n_changed > c.change_pixel_threshold
    n_newly = jnp.sum(newly).astype(jnp.int32)
    terminal = ~jnp.any(active)
    reward = (c.reward_goal * (terminal & (n_newly > 0)) + c.reward_subgoal * n_newly
              + c.reward_no_change * (~changed)).astype(jnp.float32)
    step_count = state.step_count + 1
    no_change = jnp.where(changed, 0, state.no_change_count + 1).astype(jnp.int32)
    sorted_count = state.sorted_count + n_newly
    limit = c.base_step_limit + c.step_limit_per_sorted * sorted_count
    truncated = ~terminal & ((no_change > c.max_no_change) | (step_count >= limit))
    return state.replace(
        data=data, obs=obs, geom_map=geom_map, active=active, reward=reward, terminal=terminal,
        truncated=truncated, step_count=step_count, no_change_count=no_change,
        sorted_count=sorted_count,
        metrics=dict(changed=changed, changed_pixels=n_changed.astype(jnp.int32), newly_sorted=n_newly))

  # --- pictures ------------------------------------------------------------------------------------
  def object_index_map(self, geom_map: jax.Array) -> jax.Array:
    """Per pixel: object slot index, -1 for table, -2 for the left and -3 for the right goal line."""
    lut = np.full(self.mj_model.ngeom + 1, -1, np.int32)
    lut[self.object_geom_ids] = np.arange(self.config.n_objects)
    lut[mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_GEOM, "goal_line_left")] = -2
    lut[mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_GEOM, "goal_line_right")] = -3
    return jnp.asarray(lut)[geom_map]  # geom id -1 wraps to the last entry (-1)
