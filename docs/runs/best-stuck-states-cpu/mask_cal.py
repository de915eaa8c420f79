import sys, time, json
import numpy as np, jax, jax.numpy as jnp
from mjxsort import evaluation as ev, scenes as sc
from mjxsort.dqn import Agent
run, q, mask = ev.load_run("checkpoints/best")
scene_list = sc.load_scenes("protocol")
O = sc.SceneObject
# sorted objects against the side walls (in their goal regions), two unsorted against the top and bottom walls
scene_list.append(sc.Scene("walls_sorted", (O("cube", -0.185, 0.1), O("cube", -0.185, -0.05), O("cube", 0.0, 0.18),
                                            O("cuboid", 0.185, 0.12), O("cuboid", 0.185, -0.1), O("cuboid", 0.05, -0.18, 0.0))))
env = ev.env_for_scenes(run.env, scene_list)
specs = sc.batch_specs(scene_list, env.config)
c = env.config
agent = Agent(run.agent, run.net, c.n_rotations)
edge_px = max(1, round(0.03 / c.workspace_size * c.heightmap_size))
n_per = int(sys.argv[1]) if len(sys.argv) > 1 else 64
scenes = [int(s) for s in sys.argv[2].split(",")] if len(sys.argv) > 2 else [0, 10, 20, 30]
step = jax.jit(jax.vmap(env.step, in_axes=(None, 0)))
reset = jax.jit(env.reset_to)
prob_fn = jax.jit(lambda obs: jax.nn.sigmoid(agent.mask_net.apply(mask, obs[None])[0]))
rng = np.random.default_rng(0)
rows = []
for i in scenes:
  state = reset(jax.tree.map(lambda x: x[i], specs))
  p = np.asarray(prob_fn(state.obs))  # (H, W, R)
  H, W, R = p.shape
  yy, xx, rr = np.meshgrid(np.arange(H), np.arange(W), np.arange(R), indexing="ij")
  edge = np.minimum(np.minimum(yy, xx), np.minimum(H - 1 - yy, W - 1 - xx)) < edge_px
  open_ = p >= run.explore.mask_threshold
  acts = []
  for region in (edge & open_, ~edge & open_):
    idx = np.flatnonzero(region)
    pick = rng.choice(idx, size=min(n_per, idx.size), replace=False)
    acts += [(int(rr.flat[k]), int(yy.flat[k]), int(xx.flat[k])) for k in pick]
  a = jnp.asarray(acts, jnp.int32)
  t = time.time()
  nxt = step(state, a)
  changed = np.asarray(nxt.metrics["changed"])
  dt = time.time() - t
  for (r_, y_, x_), ch in zip(acts, changed):
    d = min(y_, x_, H - 1 - y_, W - 1 - x_)
    rows.append(dict(scene=i, rot=r_, row=y_, col=x_, edge_px=d, near_edge=bool(d < edge_px), p=float(p[y_, x_, r_]), changed=bool(ch)))
  print(f"scene {i}: {len(acts)} pushes in {dt:.1f} s; open near edge {int((edge & open_).sum())}, elsewhere {int((~edge & open_).sum())}", flush=True)
json.dump(rows, open(sys.argv[3] if len(sys.argv) > 3 else "/tmp/mc/rows.json", "w"))
for ne in (True, False):
  sel = [r for r in rows if r["near_edge"] == ne]
  ps = np.array([r["p"] for r in sel]); ch = np.array([r["changed"] for r in sel])
  print("near edge" if ne else "elsewhere", len(sel), "mean p %.3f changed %.3f" % (ps.mean(), ch.mean()))
  for lo, hi in ((0.14, 0.3), (0.3, 0.5), (0.5, 0.8), (0.8, 1.01)):
    m = (ps >= lo) & (ps < hi)
    if m.any(): print(f"  p in [{lo},{hi}): n {m.sum()}, mean p {ps[m].mean():.3f}, changed {ch[m].mean():.3f}")
