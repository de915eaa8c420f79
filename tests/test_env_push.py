"""Push primitive, sorting, rewards and episode rules, on a tiny 32 x 32 scene."""

import math

import numpy as np
import pytest

from conftest import jitted, spec, tiny_env
from mjxsort.env import heightmap as hm


def push_towards(env, obj_xy, rotation, obj_half_extent):
  """The action whose push starts just behind the object (outside the push-height window) and
  moves through its centre in direction `rotation`."""
  c = env.config
  angle = rotation * 2 * math.pi / c.n_rotations
  d = np.array([math.cos(angle), math.sin(angle)])
  back = obj_half_extent + c.window_half_pixels * c.pixel_size + c.finger_width / 2 + 0.004
  x, y = np.asarray(obj_xy) - back * d
  row, col = hm.world_to_pixel(c, x, y)
  return np.array([rotation, row, col], np.int32)


def test_push_moves_cube_along_commanded_direction(env11):
  reset_to, step = jitted(env11)
  for rotation in (0, 1):  # +x and +y with 4 rotations
    state = reset_to(spec(env11, {0: (0.0, 0.0, 0.0)}))
    before = np.asarray(env11.object_positions(state.data))[0]
    state = step(state, push_towards(env11, before[:2], rotation, 0.02))
    after = np.asarray(env11.object_positions(state.data))[0]
    move = after[:2] - before[:2]
    along = np.array([math.cos(rotation * math.pi / 2), math.sin(rotation * math.pi / 2)])
    # The finger starts ~1.5-2.5 cm behind the cube's face and travels 5 cm.
    assert 0.02 < move @ along < 0.055, move
    assert abs(move @ np.array([-along[1], along[0]])) < 0.006, move
    assert bool(state.metrics["changed"])
    assert float(state.reward) == 0.0
    assert abs(after[2] - 0.02) < 0.002  # still resting on the table


def test_push_on_empty_table_is_no_change(env11):
  reset_to, step = jitted(env11)
  state = reset_to(spec(env11, {0: (0.1, 0.1, 0.0)}))
  state = step(state, np.array([2, 4, 16], np.int32))  # far from the cube, at y = -0.14
  assert not bool(state.metrics["changed"])
  assert float(state.reward) == pytest.approx(-0.5)
  assert int(state.no_change_count) == 1


def test_cube_into_its_region_gives_two_and_is_removed(env11):
  reset_to, step = jitted(env11)
  state = reset_to(spec(env11, {0: (-0.08, 0.0, 0.0), 1: (0.05, 0.1, 0.0)}))
  state = step(state, push_towards(env11, (-0.08, 0.0), 2, 0.02))  # push towards -x
  assert float(state.reward) == pytest.approx(2.0)
  assert not bool(state.terminal)
  assert list(np.asarray(state.active)) == [False, True]
  assert int(state.sorted_count) == 1
  assert np.allclose(np.asarray(env11.object_positions(state.data))[0], env11.park[0])


def test_last_object_gives_twelve_and_terminal(env11):
  reset_to, step = jitted(env11)
  state = reset_to(spec(env11, {1: (0.08, 0.0, 0.0)}))  # cuboid, belongs right
  state = step(state, push_towards(env11, (0.08, 0.0), 0, 0.04))
  assert float(state.reward) == pytest.approx(12.0)
  assert bool(state.terminal) and not bool(state.truncated)


def test_object_in_wrong_region_stays(env11):
  reset_to, step = jitted(env11)
  state = reset_to(spec(env11, {0: (0.14, 0.0, 0.0), 1: (-0.14, 0.0, math.pi / 2)}))
  assert list(np.asarray(state.active)) == [True, True]
  state = step(state, push_towards(env11, (0.14, 0.0), 0, 0.02))  # cube pushed further right
  assert list(np.asarray(state.active)) == [True, True]
  assert float(state.reward) == 0.0


def test_object_starting_in_own_region_is_removed(env11):
  reset_to, _ = jitted(env11)
  state = reset_to(spec(env11, {0: (-0.15, 0.0, 0.0), 1: (0.0, 0.0, 0.0)}))
  assert list(np.asarray(state.active)) == [False, True]
  assert int(state.sorted_count) == 0


def test_removed_object_never_drifts_and_is_invisible(env11):
  reset_to, step = jitted(env11)
  state = reset_to(spec(env11, {0: (-0.08, 0.0, 0.0), 1: (0.05, 0.1, 0.0)}))
  state = step(state, push_towards(env11, (-0.08, 0.0), 2, 0.02))
  parked = np.asarray(state.data.qpos).reshape(-1, 7)[0].copy()
  for _ in range(3):
    state = step(state, np.array([0, 2, 2], np.int32))
    np.testing.assert_array_equal(np.asarray(state.data.qpos).reshape(-1, 7)[0], parked)
    np.testing.assert_array_equal(np.asarray(state.data.qvel).reshape(-1, 6)[0], 0.0)
  obj_map = np.asarray(env11.object_index_map(state.geom_map))
  assert not np.any(obj_map == 0)  # the removed cube is in no pixel
  assert np.any(obj_map == 1)


def test_truncation_after_more_than_five_no_change_pushes(env11):
  reset_to, step = jitted(env11)
  state = reset_to(spec(env11, {0: (0.0, 0.0, 0.0)}))
  empty = np.array([0, 2, 2], np.int32)
  for i in range(6):
    assert not bool(state.truncated)
    state = step(state, empty)
  assert int(state.no_change_count) == 6
  assert bool(state.truncated) and not bool(state.terminal)


def test_step_limit_grows_with_sorted_objects():
  env = tiny_env(n_cubes=2, n_cuboids=0, base_step_limit=2, step_limit_per_sorted=1, max_no_change=99)
  reset_to, step = jitted(env)
  state = reset_to(spec(env, {0: (-0.08, 0.0, 0.0), 1: (0.05, 0.0, 0.0)}))
  state = step(state, push_towards(env, (-0.08, 0.0), 2, 0.02))  # sorts one: limit 2 + 1 = 3
  assert int(state.sorted_count) == 1 and not bool(state.truncated)
  state = step(state, np.array([0, 2, 2], np.int32))
  assert not bool(state.truncated)  # step 2 < 3
  state = step(state, np.array([0, 2, 2], np.int32))
  assert bool(state.truncated)      # step 3 reaches 3


def test_no_penetration_or_escape_in_random_pushes():
  import jax
  env = tiny_env()
  reset = jax.jit(env.reset)
  _, step = jitted(env)
  from mjxsort import policies
  key = jax.random.PRNGKey(3)
  state = reset(key)
  half = env.half_sizes
  for i in range(8):
    key, k = jax.random.split(key)
    action = np.asarray(policies.heuristic_action(env, state, k)) if i % 2 else np.asarray(
        policies.random_action(env, state, k))
    state = step(state, action)
    pos = np.asarray(env.object_positions(state.data))
    act = np.asarray(state.active)
    # lowest point of each box >= -2 mm (boxes may rest on an edge but not sink into the table)
    assert np.all(pos[act, 2] > half[act].min(axis=1) - 0.002), pos
    assert np.all(np.abs(pos[act, :2]) < env.config.half_size - 0.01), pos
    # No explosion: a push moves at ~0.25 m/s and an object toppling off a 4 cm stack reaches
    # < 1 m/s and spins at some rad/s; a blown-up solve gives tens to thousands.
    qvel = np.abs(np.asarray(state.data.qvel)).reshape(-1, 6)
    assert np.all(qvel[:, :3] < 1.5) and np.all(qvel[:, 3:] < 40.0), qvel


def test_out_of_range_action_raises(env11):
  reset_to, _ = jitted(env11)
  state = reset_to(spec(env11, {0: (0.0, 0.0, 0.0)}))
  for bad, word in (([4, 0, 0], "rotation"), ([0, 32, 0], "row"), ([0, 0, -1], "col")):
    with pytest.raises(ValueError, match=word):
      env11.step(state, np.array(bad, np.int32))
  with pytest.raises(ValueError, match="3 integers"):
    env11.step(state, np.array([0.5, 1, 1]))



def test_push_height_is_taken_where_the_finger_comes_down():
  """At a border pixel the finger comes down at the start clipped to the walls (with a 1 cm margin
  at 32 x 32: one pixel further in), and the push-height window must be taken there. A cuboid 2 cm
  high whose end reaches that window but not the border pixel's window sets the height."""
  env = tiny_env(n_cubes=1, n_cuboids=1, wall_margin=0.01)  # the margin test's 1 cm env, cached
  reset_to, _ = jitted(env)
  c = env.config
  limit = c.half_size - c.finger_width / 2 - c.wall_margin
  k = c.window_half_pixels
  state = reset_to(spec(env, {1: (-0.13, 0.0, 0.0)}))  # slot 1: the cuboid, x in [-0.17, -0.09]
  row, _ = hm.world_to_pixel(c, 0.0, 0.0)
  start_row, start_col = hm.world_to_pixel(c, -limit, 0.0)
  assert start_col == 1 and k == 1  # the geometry this test is about
  heights = np.asarray(state.obs)
  # only the window at the clipped start sees the cuboid
  assert heights[row - k:row + k + 1, :k + 1].max() < 0.005 and heights[row, start_col + k] > 0.015
  start, _, bottom = env.push_geometry(state.obs, np.array([0, row, 0], np.int32))
  np.testing.assert_allclose(np.asarray(start), [-limit, hm.pixel_to_world(c, row, 0)[1]], atol=1e-6)
  np.testing.assert_allclose(float(bottom), 0.02 + c.push_clearance, atol=1e-3)


# {} is the default 2 mm margin: the cached env11, compiled once for the whole module
@pytest.mark.parametrize("margin, pushed_out", [({}, True), ({"wall_margin": 0.01}, False)])
def test_an_object_next_to_the_wall_of_the_wrong_region_can_be_pushed_out(margin, pushed_out):
  """A cube dropped at the edge of the centre region (x = 0.155, 2.5 cm from the wall of the
  cuboids' region). With the default 2 mm wall margin the finger fits behind it, comes down on the
  table and pushes it more than 3.5 cm back towards the middle; with 1 cm the clipped start lies
  over the cube and the finger rides over it (the scene cannot be completed)."""
  env = tiny_env(n_cubes=1, n_cuboids=1, **margin)
  reset_to, step = jitted(env)
  c = env.config
  state = reset_to(spec(env, {0: (0.155, 0.0, 0.0)}))
  before = np.asarray(env.object_positions(state.data))[0]
  row, _ = hm.world_to_pixel(c, 0.0, before[1])
  action = np.array([c.n_rotations // 2, row, c.heightmap_size - 1], np.int32)  # -x from the border
  _, _, bottom = env.push_geometry(state.obs, action)
  after = np.asarray(env.object_positions(step(state, action).data))[0]
  if pushed_out:
    assert float(bottom) < 0.01  # the finger comes down on the table, behind the cube
    assert before[0] - after[0] > 0.035, (before, after)
  else:
    assert float(bottom) > 0.04  # on top of the cube
    assert abs(before[0] - after[0]) < 0.005, (before, after)
