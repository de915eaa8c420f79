"""Run checkpoints/best (plain SGD 3e-4) on a few protocol scenes on the CPU; for every episode
the no-change rule ended, rebuild the state where its closing no-change run began and test the
checkpoint's (un-adapted) mask net there: simulate sampled open pushes, near the walls and elsewhere."""
import sys, time, json
import numpy as np, jax, jax.numpy as jnp
from mjxsort import evaluation as ev, scenes as sc
from mjxsort.dqn import Agent
run, q, mask = ev.load_run("checkpoints/best")
all_scenes = sc.load_scenes("protocol")
ids = [int(s) for s in sys.argv[1].split(",")]
scene_list = [all_scenes[i] for i in ids]
env = ev.env_for_scenes(run.env, sc.load_scenes("protocol"))
specs = sc.batch_specs(scene_list, env.config)
c = env.config
t0 = time.time()
traces = ev.run_episodes(env, specs, "checkpoint", ev.EvalConfig(adapt_optimizer="sgd", adapt_learning_rate=3e-4),
                         run, q, mask, scene_ids=ids)
print(f"episodes in {time.time() - t0:.0f} s: stuck {traces['stuck'].tolist()} steps {traces['steps'].tolist()}", flush=True)
agent = Agent(run.agent, run.net, c.n_rotations)
edge_px = max(1, round(0.03 / c.workspace_size * c.heightmap_size))
step = jax.jit(jax.vmap(env.step, in_axes=(None, 0)))
reset = jax.jit(env.reset_to)
prob_fn = jax.jit(lambda obs: jax.nn.sigmoid(agent.mask_net.apply(mask, obs[None])[0]))
observe = jax.jit(lambda data: env._observe(data))
rng = np.random.default_rng(0)
rows, heightmaps = [], {}
n_per = int(sys.argv[2])
for k, i in enumerate(ids):
  if not traces["stuck"][k]:
    continue
  n = int(traces["valid"][k].sum())
  t_start = n - (c.max_no_change + 1)  # the closing run's first push
  state = reset(jax.tree.map(lambda x: x[k], specs))
  data = state.data.replace(qpos=jnp.asarray(traces["qpos"][k][t_start]))
  data, obs, geom_map = observe(data)
  # the episode's other state fields at that step don't change a push's physics or its change flag
  state = state.replace(data=data, obs=obs, geom_map=geom_map)
  p = np.asarray(prob_fn(obs))
  heightmaps[all_scenes[i].name] = np.asarray(obs)
  H, W, R = p.shape
  yy, xx, rr = np.meshgrid(np.arange(H), np.arange(W), np.arange(R), indexing="ij")
  edge = np.minimum(np.minimum(yy, xx), np.minimum(H - 1 - yy, W - 1 - xx)) < edge_px
  open_ = p >= run.explore.mask_threshold
  closing = [tuple(a) for a in traces["action"][k][t_start:n].tolist()]
  acts = list(closing)
  regions = [edge & open_, ~edge & open_]
  if len(sys.argv) > 4 and sys.argv[4] == "shut":  # and the pushes the mask shuts
    regions += [edge & ~open_, ~edge & ~open_]
  for region in regions:
    idx = np.flatnonzero(region)
    pick = rng.choice(idx, size=min(n_per, idx.size), replace=False)
    acts += [(int(rr.flat[j]), int(yy.flat[j]), int(xx.flat[j])) for j in pick]
  changed = np.asarray(step(state, jnp.asarray(acts, jnp.int32)).metrics["changed"])
  for j, ((r_, y_, x_), ch) in enumerate(zip(acts, changed)):
    d = min(y_, x_, H - 1 - y_, W - 1 - x_)
    rows.append(dict(scene=all_scenes[i].name, closing=j < len(closing), edge_px=d, near_edge=bool(d < edge_px),
                     open=bool(p[y_, x_, r_] >= run.explore.mask_threshold),
                     p=float(p[y_, x_, r_]), changed=bool(ch), action=[r_, y_, x_]))
  print(f"{all_scenes[i].name}: stuck after {n} pushes; closing pushes {closing}, p "
        f"{[round(float(p[a[1], a[2], a[0]]), 2) for a in closing]}, changed now {changed[:len(closing)].tolist()}; "
        f"open near edge {int((edge & open_).sum())}, elsewhere {int((~edge & open_).sum())}", flush=True)
json.dump(rows, open(sys.argv[3], "w"))
np.savez_compressed(sys.argv[3].replace(".json", "_heightmaps.npz"), **heightmaps)
for label, sel in (("near edge, open", lambda r: r["near_edge"] and r["open"] and not r["closing"]),
                   ("elsewhere, open", lambda r: not r["near_edge"] and r["open"] and not r["closing"]),
                   ("near edge, shut", lambda r: r["near_edge"] and not r["open"] and not r["closing"]),
                   ("elsewhere, shut", lambda r: not r["near_edge"] and not r["open"] and not r["closing"])):
  s = [r for r in rows if sel(r)]
  if not s: continue
  ps = np.array([r["p"] for r in s]); ch = np.array([r["changed"] for r in s])
  print(label, len(s), "mean p %.3f changed %.3f" % (ps.mean(), ch.mean()))
  for lo, hi in ((0.0, 0.14), (0.14, 0.3), (0.3, 0.5), (0.5, 0.8), (0.8, 1.01)):
    m = (ps >= lo) & (ps < hi)
    if m.any(): print(f"  p in [{lo},{hi}): n {m.sum()}, mean p {ps[m].mean():.3f}, changed {ch[m].mean():.3f}")
