"""Where a profiled program's device time goes: reads the Perfetto trace that
`jax.profiler.trace(DIR, create_perfetto_trace=True)` writes and sums the kernels' time per
name on the accelerator's tracks (CPU-only traces have no device tracks: then the host's XLA
threads are summed instead).

  python bench/profile_summary.py DIR [--top 25] [--steps N] [--hlo FILE --scopes a,b]
  (N: profiled steps, for per-step ms; FILE: the program's compiled HLO text, to sum per
  jax.named_scope)

Prints one JSON line per kernel name (total and per-step ms, share of the busy time), then one
line with the totals. `compile_summary` reads a trace of a compilation instead: the compiler's
own host events (its passes, autotuning, code generation) per name.
"""

import argparse
import collections
import glob
import gzip
import json
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from common import emit  # noqa: E402


def load_events(trace_dir: str) -> list[dict]:
  paths = sorted(glob.glob(os.path.join(trace_dir, "**", "perfetto_trace.json.gz"), recursive=True))
  if not paths:
    raise FileNotFoundError(f"no perfetto_trace.json.gz under {trace_dir}")
  with gzip.open(paths[-1]) as f:
    return json.load(f)["traceEvents"]


def kernel_stats(events: list[dict]) -> tuple[dict[str, float], dict[str, int], float, str]:
  """Total microseconds per event name on the device tracks (or the host's XLA threads), the
  number of events (launches) per name, the span from the first event's start to the last one's
  end (us: busy time plus the gaps between kernels), and which tracks were summed."""
  processes = {e["pid"]: e["args"]["name"] for e in events if e.get("ph") == "M" and e.get("name") == "process_name"}
  threads = {(e["pid"], e["tid"]): e["args"]["name"] for e in events
             if e.get("ph") == "M" and e.get("name") == "thread_name"}
  device = {pid for pid, name in processes.items() if name.startswith("/device:")}
  if device:
    # a GPU trace shows the same time on several lines (modules, ops, streams): sum one of them,
    # the HLO ops where there are any, else the streams' kernels
    names = {key: name for key, name in threads.items() if key[0] in device}
    pick = ({k for k, n in names.items() if n == "XLA Ops"} or {k for k, n in names.items() if "Stream" in n}
            or set(names))
    keep = lambda e: (e["pid"], e.get("tid")) in pick
    where = "device: " + ", ".join(sorted({names[k] for k in pick}))[:200]
  else:
    xla = {key for key, name in threads.items() if "XLA" in name and "Client" not in name}
    keep, where = (lambda e: (e["pid"], e.get("tid")) in xla), "host XLA threads"
  totals, counts, start, end = collections.Counter(), collections.Counter(), float("inf"), 0.0
  for e in events:
    if e.get("ph") == "X" and keep(e):
      name = e.get("args", {}).get("hlo_op") or e["name"]
      totals[name] += float(e.get("dur", 0.0))
      counts[name] += 1
      start, end = min(start, float(e["ts"])), max(end, float(e["ts"]) + float(e.get("dur", 0.0)))
  return dict(totals), dict(counts), max(0.0, end - start), where


def by_kind(totals: dict[str, float]) -> dict[str, float]:
  """The same times summed over names that differ only in their number (fusion.12, fusion.40)."""
  kinds = collections.Counter()
  for name, us in totals.items():
    kinds[re.sub(r"[._]\d+$", "", name)] += us
  return dict(kinds)


def op_scopes(hlo_text: str, scopes: tuple[str, ...]) -> dict[str, str]:
  """HLO instruction name -> the `scopes` (jax.named_scope names) in its op_name, joined by '/'
  ("other" where none): read off a compiled program's text (`compiled.as_text()`), whose
  instruction names are the `hlo_op`s of the trace."""
  def unwrap(part):  # transformations wrap scope names: vmap(physics), transpose(jvp(update))
    while (m := re.fullmatch(r"\w+\((.*)\)", part)):
      part = m.group(1)
    return part

  out = {}
  for m in re.finditer(r"%([\w.\-]+) = [^\n]*?op_name=\"([^\"]*)\"", hlo_text):
    parts = [p for p in map(unwrap, m.group(2).split("/")) if p in scopes]
    out[m.group(1)] = "/".join(dict.fromkeys(parts)) or "other"
  return out


def scope_times(totals: dict[str, float], names_to_scope: dict[str, str]) -> dict[str, float]:
  times = collections.Counter()
  for name, us in totals.items():
    times[names_to_scope.get(name, "other")] += us
  return dict(times)


def emit_summary(trace_dir: str, steps: int, top: int = 25, hlo_text: str = "", scopes=(), **fields) -> None:
  """One JSON line per kernel and per kernel kind (the `top` largest), one per named scope where
  the program's HLO text is given, and one with the totals."""
  totals, counts, span, where = kernel_stats(load_events(trace_dir))
  busy = float(sum(totals.values()))
  share = lambda us: us / busy if busy else 0.0
  for name, us in sorted(totals.items(), key=lambda kv: -kv[1])[:top]:
    emit(bench="profile_kernel", **fields, name=name[:120], ms_per_step=us / 1e3 / steps, share=share(us))
  for kind, us in sorted(by_kind(totals).items(), key=lambda kv: -kv[1])[:top]:
    emit(bench="profile_kind", **fields, kind=kind[:120], ms_per_step=us / 1e3 / steps, share=share(us))
  if hlo_text:
    names_to_scope = op_scopes(hlo_text, tuple(scopes))
    launches = scope_times(counts, names_to_scope)
    for scope, us in sorted(scope_times(totals, names_to_scope).items(), key=lambda kv: -kv[1]):
      emit(bench="profile_scope", **fields, scope=scope, ms_per_step=us / 1e3 / steps, share=share(us),
           launches_per_step=launches.get(scope, 0) / steps)
  # span - busy: the device idles between kernels (launch gaps, host work); a step made of many
  # short kernels shows it as a span well above its busy time
  emit(bench="profile_total", **fields, tracks=where, busy_ms_per_step=busy / 1e3 / steps,
       span_ms_per_step=span / 1e3 / steps, launches_per_step=sum(counts.values()) / steps, kernels=len(totals))


def compile_trace(trace_dir: str):
  """A jax.profiler.trace for a compilation: without Python's frames, which would fill the
  tracer's event buffer (1,000,000 events) before the compiler's own events."""
  import jax
  options = jax.profiler.ProfileOptions()
  options.python_tracer_level = 0
  return jax.profiler.trace(trace_dir, create_perfetto_trace=True, profiler_options=options)


def traced_compile(lowered, trace_dir: str, **fields):
  """Compiles a lowered program under `compile_trace` and prints `compile_summary` of it (the
  fields label the lines); returns the executable and the seconds the compilation took."""
  import time
  t0 = time.perf_counter()
  with compile_trace(trace_dir):
    compiled = lowered.compile()
  seconds = time.perf_counter() - t0
  compile_summary(trace_dir, seconds, **fields)
  return compiled, seconds


def compile_summary(trace_dir: str, wall_s: float, top: int = 40, **fields) -> None:
  """Where a traced compilation's host time goes: one JSON line per event name of XLA's own
  (TraceMe) events, the `top` largest by inclusive seconds summed over threads, with their count
  and how many threads ran them; then one line with the busy seconds per thread. Python frames
  (names starting with "$") are left out. Nested events each count their whole duration, so the
  names' seconds overlap and do not add up; `threads` > 1 means the compiler ran it in parallel."""
  events = load_events(trace_dir)
  totals, counts, threads = collections.Counter(), collections.Counter(), collections.defaultdict(set)
  thread_busy = collections.Counter()
  spans = collections.defaultdict(list)
  for e in events:
    if e.get("ph") != "X" or str(e.get("name", "")).startswith("$"):
      continue
    key = (e["pid"], e.get("tid"))
    name = re.sub(r"\s+", " ", str(e["name"]))[:160]
    totals[name] += float(e.get("dur", 0.0))
    counts[name] += 1
    threads[name].add(key)
    spans[key].append((float(e["ts"]), float(e["ts"]) + float(e.get("dur", 0.0))))
  for key, intervals in spans.items():  # the union of each thread's events: its busy time
    end = -float("inf")
    for a, b in sorted(intervals):
      if b > end:
        thread_busy[key] += b - max(a, end)
        end = b
  for name, us in totals.most_common(top):
    emit(bench="compile_event", **fields, name=name, seconds=us / 1e6, count=counts[name],
         threads=len(threads[name]), share_of_wall=us / 1e6 / wall_s if wall_s else 0.0)
  busy = sorted((us / 1e6 for us in thread_busy.values()), reverse=True)
  emit(bench="compile_threads", **fields, wall_s=wall_s, threads=len(busy),
       busy_s_per_thread=[round(b, 1) for b in busy[:24]], busy_s_total=sum(busy))


def main():
  p = argparse.ArgumentParser()
  p.add_argument("trace_dir")
  p.add_argument("--top", type=int, default=25)
  p.add_argument("--steps", type=int, default=1)
  p.add_argument("--hlo", default="", help="the program's compiled HLO text: also sum per named scope")
  p.add_argument("--scopes", default="", help="comma-separated jax.named_scope names for --hlo")
  args = p.parse_args()
  hlo = open(args.hlo).read() if args.hlo else ""
  emit_summary(args.trace_dir, args.steps, args.top, hlo_text=hlo, scopes=tuple(filter(None, args.scopes.split(","))))


if __name__ == "__main__":
  main()
