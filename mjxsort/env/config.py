"""Configuration of the bin-sorting task. Thesis values are the defaults."""

from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class EnvConfig:
  """Everything that defines the bin-sorting task, its physics and its observation."""

  # --- workspace -------------------------------------------------------------------------------
  workspace_size: float = 0.4
  """Edge length of the square table workspace in metres; origin at its centre."""
  goal_region_width: float = 0.1
  """Width of each goal strip at the left (x < -w') and right (x > +w') edge; w' = size/2 - width."""
  goal_line_width: float = 0.004
  """Width of the raised line marking each goal region (at least one pixel, so it shows in depth)."""
  goal_line_height: float = 0.0015
  """Height of the goal lines above the table (visible in depth, no collision)."""
  spawn_region: tuple[float, float] = (0.32, 0.15)
  """Size (x, y) of the centre region in which training objects are dropped."""

  # --- objects ---------------------------------------------------------------------------------
  n_cubes: int = 3
  """Number of green cube slots (they belong in the left goal region)."""
  n_cuboids: int = 3
  """Number of red cuboid slots (they belong in the right goal region)."""
  cube_size: float = 0.04
  """Edge length of a cube."""
  cuboid_size: tuple[float, float, float] = (0.08, 0.04, 0.02)
  """Edge lengths (x, y, z) of a cuboid, lying flat."""
  object_density: float = 500.0
  """Density of all objects in kg/m^3 (wood)."""
  object_friction: float = 0.5
  """Sliding friction of the objects (MuJoCo takes the max of the two geoms in contact)."""

  # --- push primitive --------------------------------------------------------------------------
  n_rotations: int = 8
  """K, the number of push orientations; orientation r pushes at r * 360/K degrees from +x to +y."""
  push_length: float = 0.05
  """Length of the straight part of a push in metres."""
  finger_width: float = 0.02
  """Edge length of the square pusher finger, and width of the window for the push height."""
  finger_height: float = 0.04
  """Height of the pusher finger."""
  push_clearance: float = 0.003
  """The finger's bottom goes this far above the highest point under the finger window."""
  approach_height: float = 0.15
  """Height above the table from which the finger comes down and to which it lifts."""
  wall_margin: float = 0.002
  """Push ends are clipped so that the finger's face stays this far inside the walls. The thesis
  names none; 2 mm lets the finger behind objects dropped near the wall of the wrong region (the
  heuristic completes 97.5 % of the protocol at 64 x 64 against 87.5 % with 1 cm, docs/RESULTS.md)."""

  # --- physics ---------------------------------------------------------------------------------
  # 24 physics steps per push (the first version had 72: 8 ms steps, 6 down, 40 along, 6 up, 20
  # settle). The short schedule runs a push in a third of the time with the heuristic's protocol
  # results unchanged or better and MJX as close to the C engine as the push's own sensitivity
  # allows (docs/PERFORMANCE.md, ninth session).
  timestep: float = 0.01
  """Physics timestep in seconds."""
  solver_iterations: int = 4
  """Constraint solver iterations per physics step."""
  ls_iterations: int = 4
  """Line-search iterations of the constraint solver."""
  solver_without_control_flow: bool | None = None
  """Run MJX's solver as exactly solver_iterations masked iterations (each computed, then kept
  only where MJX's own loop would still run), without while loops or conds: MJX's arithmetic
  without the host round trip that each loop trip costs on a GPU (mjxsort/env/solver_loops.py;
  rounding differs, so contact-rich scenes part as under any tiny perturbation:
  bench/solver_drift.py). None: on where JAX's default backend is a GPU (one push 16.8
  instead of 22.3 ms on an H200), off elsewhere (on a CPU it compiles about twice as long and a
  batch of 16 runs 28 % slower: every iteration is computed, also after the solver converged)."""
  descend_steps: int = 0
  """Physics steps for the finger to come down to the push height. 0: it is placed there at once;
  coming down would touch nothing, since the push height clears everything under the finger."""
  push_steps: int = 16
  """Physics steps for the 5 cm straight move (0.16 s at 10 ms: 0.31 m/s)."""
  lift_steps: int = 0
  """Physics steps for lifting the finger (0: it is parked away at once after the move)."""
  settle_steps: int = 8
  """Physics steps after the finger left, so that the scene comes to rest."""
  reset_settle_steps: int = 60
  """Physics steps for dropped objects to come to rest at reset."""

  # --- heightmap -------------------------------------------------------------------------------
  heightmap_size: int = 224
  """Heightmap resolution (square), pixels per side."""
  ray_rows_per_chunk: int = 28
  """Heightmap rows cast at once (the largest divisor of the map size up to this); fewer rows need
  less memory for large batches."""
  ray_origin_height: float = 0.5
  """Height from which the vertical rays are cast."""

  # --- rewards and episode rules ---------------------------------------------------------------
  reward_goal: float = 10.0
  """R_goal: given when the last object leaves the scene."""
  reward_subgoal: float = 2.0
  """R_subgoal per object pushed into its own goal region by this push."""
  reward_no_change: float = -0.5
  """R_change when the push caused no detectable change."""
  change_height: float = 0.01
  """A pixel changed when its height changed by more than this (metres)..."""
  change_max_height: float = 0.3
  """...and by less than this (larger jumps are ignored as sensor noise, as in VPG)."""
  change_pixels_224: int = 300
  """A push changed the scene when more than this many pixels changed, at 224 x 224."""
  max_no_change: int = 5
  """Truncate after more than this many consecutive pushes without change."""
  base_step_limit: int = 60
  """Truncate when the step count reaches base_step_limit + step_limit_per_sorted * sorted."""
  step_limit_per_sorted: int = 20
  """Extra steps granted per object sorted in the episode."""

  def __post_init__(self):
    def positive(name):
      if getattr(self, name) <= 0:
        raise ValueError(f"EnvConfig.{name} must be positive, got {getattr(self, name)!r}")

    for name in ("workspace_size", "goal_region_width", "cube_size", "push_length", "finger_width",
                 "finger_height", "timestep", "solver_iterations", "ls_iterations", "push_steps",
                 "heightmap_size", "ray_rows_per_chunk", "n_rotations", "object_density"):
      positive(name)
    for name in ("n_cubes", "n_cuboids", "descend_steps", "lift_steps", "settle_steps",
                 "reset_settle_steps", "max_no_change", "base_step_limit", "step_limit_per_sorted"):
      if getattr(self, name) < 0:
        raise ValueError(f"EnvConfig.{name} must be >= 0, got {getattr(self, name)!r}")
    if not (self.solver_without_control_flow is None or isinstance(self.solver_without_control_flow, bool)):
      raise ValueError("EnvConfig.solver_without_control_flow must be True, False or None (by backend), "
                       f"got {self.solver_without_control_flow!r}")
    if self.n_cubes + self.n_cuboids == 0:
      raise ValueError("EnvConfig needs at least one object slot (n_cubes + n_cuboids > 0)")
    if 2 * self.goal_region_width >= self.workspace_size:
      raise ValueError("EnvConfig.goal_region_width must be less than half the workspace")

  # --- derived quantities ----------------------------------------------------------------------
  @property
  def n_objects(self) -> int:
    return self.n_cubes + self.n_cuboids

  @property
  def half_size(self) -> float:
    return self.workspace_size / 2

  @property
  def goal_boundary(self) -> float:
    """|x| beyond which an object is inside a goal region (0.1 m by default)."""
    return self.half_size - self.goal_region_width

  @property
  def pixel_size(self) -> float:
    return self.workspace_size / self.heightmap_size

  @property
  def goal_line_visible_width(self) -> float:
    """Width of the goal lines as built: at least one pixel, so they show in coarse maps too."""
    return max(self.goal_line_width, 1.01 * self.pixel_size)

  @property
  def change_pixel_threshold(self) -> float:
    """The 300-pixel threshold scaled with the heightmap's area."""
    return self.change_pixels_224 * (self.heightmap_size / 224) ** 2

  @property
  def window_half_pixels(self) -> int:
    """Half width of the push-height window in pixels (finger half width, at least one pixel)."""
    return max(1, int(math.ceil(self.finger_width / 2 / self.pixel_size)))

  @property
  def rows_per_chunk(self) -> int:
    n = self.heightmap_size
    return max(d for d in range(1, min(self.ray_rows_per_chunk, n) + 1) if n % d == 0)

  @property
  def push_substeps(self) -> int:
    return self.descend_steps + self.push_steps + self.lift_steps + self.settle_steps


def tiny_env_config(**overrides) -> EnvConfig:
  """A small, fast configuration for CPU tests: 32 x 32 heightmap, 4 rotations, few substeps."""
  values = dict(heightmap_size=32, ray_rows_per_chunk=32, n_rotations=4, timestep=0.01,
                descend_steps=3, push_steps=20, lift_steps=3, settle_steps=8, reset_settle_steps=40)
  values.update(overrides)
  return EnvConfig(**values)
