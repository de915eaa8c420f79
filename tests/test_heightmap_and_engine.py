"""Heightmap against analytic box tops and MuJoCo's C mj_ray; MJX push against the C engine."""

import math

import jax
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from conftest import jitted, spec, tiny_env
from mjxsort.env import heightmap as hm
from mjxsort.env.scene_xml import PUSHER_PARK, RAY_GEOM_GROUPS


def _inside_rotated_box(x, y, cx, cy, yaw, hx, hy, margin):
  c, s = math.cos(yaw), math.sin(yaw)
  lx = c * (x - cx) + s * (y - cy)
  ly = -s * (x - cx) + c * (y - cy)
  return (np.abs(lx) < hx - margin) & (np.abs(ly) < hy - margin)


def _outside_rotated_box(x, y, cx, cy, yaw, hx, hy, margin):
  return ~_inside_rotated_box(x, y, cx, cy, yaw, hx + 2 * margin, hy + 2 * margin, 0.0)


def test_heightmap_matches_analytic_box_tops():
  env = tiny_env(n_cubes=1, n_cuboids=1, heightmap_size=64, ray_rows_per_chunk=16)
  reset_to, _ = jitted(env)
  cube, cuboid = (0.03, -0.05, 0.3), (-0.04, 0.08, 1.1)
  state = reset_to(spec(env, {0: cube, 1: cuboid}))
  heights = np.asarray(state.obs)
  c = env.config
  xs, ys = hm.pixel_centres(c)
  gx, gy = np.meshgrid(xs, ys)  # gx[row, col] = x of col, gy[row, col] = y of row
  pos = np.asarray(env.object_positions(state.data))
  px = c.pixel_size
  for i, (_, _, yaw) in enumerate((cube, cuboid)):
    hx, hy, hz = env.half_sizes[i]
    inside = _inside_rotated_box(gx, gy, pos[i, 0], pos[i, 1], yaw, hx, hy, px)
    assert inside.sum() > 5
    np.testing.assert_allclose(heights[inside], pos[i, 2] + hz, atol=1e-4)
    np.testing.assert_allclose(pos[i, 2], hz, atol=0.001)  # resting on the table
  far = (_outside_rotated_box(gx, gy, pos[0, 0], pos[0, 1], cube[2], *env.half_sizes[0, :2], px)
         & _outside_rotated_box(gx, gy, pos[1, 0], pos[1, 1], cuboid[2], *env.half_sizes[1, :2], px))
  line = np.abs(np.abs(gx) - c.goal_boundary) < c.goal_line_visible_width / 2
  np.testing.assert_allclose(heights[far & ~line], 0.0, atol=1e-6)
  np.testing.assert_allclose(heights[far & line], c.goal_line_height, atol=1e-5)


def test_heightmap_line_visible_at_full_resolution():
  """At 224 x 224 each goal line covers at least one full pixel column."""
  from mjxsort.env.config import EnvConfig
  c = EnvConfig()
  xs, _ = hm.pixel_centres(c)
  for sign in (-1, 1):
    assert np.sum(np.abs(xs - sign * c.goal_boundary) < c.goal_line_visible_width / 2) >= 1


def test_heightmap_matches_c_mj_ray():
  env = tiny_env(n_cubes=2, n_cuboids=2)
  state = jax.jit(env.reset)(jax.random.PRNGKey(7))
  mj_data = mjx.get_data(env.mj_model, state.data)
  mujoco.mj_kinematics(env.mj_model, mj_data)
  c = env.config
  xs, ys = hm.pixel_centres(c)
  groups = np.array(RAY_GEOM_GROUPS, np.uint8)
  geomid = np.zeros(1, np.int32)
  heights = np.zeros((c.heightmap_size,) * 2)
  ids = np.zeros((c.heightmap_size,) * 2, int)
  for r, y in enumerate(ys):
    for col, x in enumerate(xs):
      d = mujoco.mj_ray(env.mj_model, mj_data, np.array([x, y, c.ray_origin_height]),
                        np.array([0.0, 0.0, -1.0]), groups, 1, -1, geomid)
      heights[r, col] = 0.0 if d < 0 else max(c.ray_origin_height - d, 0.0)
      ids[r, col] = geomid[0]
  np.testing.assert_allclose(np.asarray(state.obs), heights, atol=2e-5)
  agree = np.mean(np.asarray(state.geom_map) == ids)
  assert agree > 0.995, agree  # pixels exactly on an edge may pick either geom
  assert np.any(heights > 0.015)  # the objects are in the picture


def _c_engine_push(env, state, action, shift=(0.0, 0.0)):
  """The same push, simulated by MuJoCo's C engine with the same model and trajectory; `shift`
  moves every object's start by (dx, dy) metres (the finger's path stays)."""
  c = env.config
  m = env.mj_model
  d = mjx.get_data(m, state.data)
  d.qpos.reshape(-1, 7)[:, :2] += shift
  r, row, col = (int(v) for v in action)
  angle = r * 2 * math.pi / c.n_rotations
  x, y = hm.pixel_to_world(c, row, col)
  limit = c.half_size - c.finger_width / 2 - c.wall_margin
  start = np.clip([x, y], -limit, limit)
  end = np.clip(start + c.push_length * np.array([math.cos(angle), math.sin(angle)]), -limit, limit)
  k = c.window_half_pixels
  srow, scol = hm.world_to_pixel(c, *start)  # the window around where the finger comes down
  window = np.pad(np.asarray(state.obs), k)[srow:srow + 2 * k + 1, scol:scol + 2 * k + 1]
  bottom = window.max() + c.push_clearance
  top = max(c.approach_height, bottom + 0.02)
  waypoints = ([(start, top - (j + 1) / c.descend_steps * (top - bottom)) for j in range(c.descend_steps)]
               + [(start + (j + 1) / c.push_steps * (end - start), bottom) for j in range(c.push_steps)]
               + [(end, bottom + (j + 1) / c.lift_steps * (top - bottom)) for j in range(c.lift_steps)])
  for xy, z in waypoints:
    d.mocap_pos[0] = [xy[0], xy[1], z + c.finger_height / 2]
    mujoco.mj_step(m, d)
  d.mocap_pos[0] = PUSHER_PARK
  for _ in range(c.settle_steps):
    mujoco.mj_step(m, d)
  return d.qpos.reshape(-1, 7)[:, :3].copy()


# The pushes compared with other engines: the cube towards +x from behind its face, then the
# cuboid towards +y, on default physics.
PUSH_PLACEMENTS = {0: (0.0, 0.0, 0.2), 1: (0.03, -0.09, 0.0)}
PUSH_ACTIONS = ([0, 16, 11], [1, 5, 18])
# The two tests of these pushes in one test process (--dist loadgroup): on a CPU the second
# reuses the first's compiled default-physics push instead of compiling it again beside it.
DEFAULT_PHYSICS_PUSH = pytest.mark.xdist_group("default_physics_push")


def default_physics_env11(**overrides):
  """One cube and one cuboid on the small map, with the default physics schedule."""
  from mjxsort.env.config import EnvConfig
  d = EnvConfig()
  return tiny_env(n_cubes=1, n_cuboids=1, timestep=d.timestep, descend_steps=d.descend_steps,
                  push_steps=d.push_steps, lift_steps=d.lift_steps, settle_steps=d.settle_steps,
                  **overrides)


@DEFAULT_PHYSICS_PUSH
def test_mjx_push_matches_c_engine():
  """Default physics on a small map. A push that slides an object is sensitive to where it
  starts: the C engine itself, with the objects started 0.1 mm to either side, ends up to a few
  mm apart (measured on the cuboid push below: 6.4 mm). MJX must land within that spread of the C
  engine's result, and within 3 mm where the spread is smaller. Measured: 0.64 and 3.33 mm (the
  same in float64 MJX, so the gap comes from the engines' different contact and solver code, not
  from rounding); with the first version's 72 steps per push: 1.16 and 0.26 mm."""
  env11 = default_physics_env11()
  reset_to, step = jitted(env11)
  state = reset_to(spec(env11, PUSH_PLACEMENTS))
  for action in PUSH_ACTIONS:
    action = np.array(action, np.int32)
    expected = _c_engine_push(env11, state, action)
    spread = max(np.abs(_c_engine_push(env11, state, action, shift) - expected).max()
                 for shift in ((1e-4, 0), (-1e-4, 0), (0, 1e-4), (0, -1e-4)))
    assert spread < 0.01, spread  # a push that is this chaotic would test nothing
    before = np.asarray(env11.object_positions(state.data))
    state_next = step(state, action)
    got = np.asarray(env11.object_positions(state_next.data))
    moved = np.linalg.norm(expected[:, :2] - before[:, :2], axis=1)
    assert moved.max() > 0.015, moved  # the push really moved something
    np.testing.assert_allclose(got, expected, atol=max(3e-3, spread))
    state = state_next


@DEFAULT_PHYSICS_PUSH
def test_solver_without_control_flow_is_mjx_solver_unrolled():
  """The masked solver (EnvConfig.solver_without_control_flow, for the GPU) against MJX's own
  solver on the two pushes above: the same object positions to float rounding (a prototype
  measured 4 nm), and no while loop or cond left in the step, where MJX's own has them."""
  import jax
  # MJX's own loops: on a CPU the default, i.e. the C-engine test's env, whose compiled push
  # this test reuses (same xdist group); elsewhere set explicitly
  if jax.default_backend() == "gpu":
    stock = default_physics_env11(solver_without_control_flow=False)
  else:
    stock = default_physics_env11()
  masked = default_physics_env11(solver_without_control_flow=True)
  actions = [np.array(a, np.int32) for a in PUSH_ACTIONS]
  positions, control_flow = [], []
  for env in (stock, masked):
    reset_to, step = jitted(env)
    state = reset_to(spec(env, PUSH_PLACEMENTS))
    jaxpr = str(jax.make_jaxpr(env.step)(state, actions[0]))
    control_flow.append((jaxpr.count("while["), jaxpr.count("cond[")))
    pushed = []
    for action in actions:
      state = step(state, action)
      pushed.append(np.asarray(env.object_positions(state.data)))
    positions.append(pushed)
  assert control_flow[0][0] > 0 and control_flow[1] == (0, 0), control_flow
  moved = np.abs(positions[0][1] - positions[0][0]).max()
  assert moved > 0.015, moved  # the second push really moved something
  for got, expected in zip(positions[1], positions[0]):
    np.testing.assert_allclose(got, expected, atol=1e-6)


def test_masked_solver_defaults_to_on_for_gpus_only():
  """None (the default) resolves by backend; an explicit setting wins on any backend. Through the
  CLI: absent leaves None, the flag pair sets it."""
  import argparse
  from mjxsort.cli import add_dataclass_flags, overrides_from_args
  from mjxsort.env.config import EnvConfig
  from mjxsort.env.solver_loops import masked_solver_for
  assert EnvConfig().solver_without_control_flow is None
  for wrong in ("yes", 1, 0):  # a truthy string or number is not taken for a setting
    with pytest.raises(ValueError, match="solver_without_control_flow must be True, False or None"):
      EnvConfig(solver_without_control_flow=wrong)
  assert [masked_solver_for(None, b) for b in ("gpu", "cpu", "tpu")] == [True, False, False]
  assert [masked_solver_for(s, b) for s in (True, False) for b in ("gpu", "cpu")] == [True, True, False, False]
  assert default_physics_env11().masked_solver is (jax.default_backend() == "gpu")
  parser = argparse.ArgumentParser()
  add_dataclass_flags(parser, EnvConfig)
  for argv, expected in (([], {}), (["--solver-without-control-flow"], {"solver_without_control_flow": True}),
                         (["--no-solver-without-control-flow"], {"solver_without_control_flow": False})):
    assert overrides_from_args(parser.parse_args(argv), EnvConfig) == expected
