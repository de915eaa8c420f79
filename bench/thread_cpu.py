"""CPU time per thread of a running process over a window, as one JSON line.

A GPU training chunk is launched kernel by kernel from host threads (while-loop bodies, thousands
of launches per iteration), so a process whose host threads are busy with something else runs
slower on the same card. Used by bench/gpu_suite.sh part g to compare a process that compiled its
chunk with one that loaded the same executable (docs/PERFORMANCE.md, fifty-fifth session: 15-21 ms
per iteration apart).

  python bench/thread_cpu.py --parent PID --after-file RUN/metrics.jsonl --window 10

waits until the file has a line (the first chunk is done), then reads /proc/<pid>/task/*/stat
twice, WINDOW seconds apart, and prints the busiest thread names (threads of one name summed),
their CPU seconds in the window, the thread count and the resident memory. Linux only.
"""
import argparse
import json
import os
import time
from collections import Counter

CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def find_python(parent: int) -> int:
  """The process itself, or its child where PARENT is a wrapper (timeout, env)."""
  try:
    with open(f"/proc/{parent}/comm") as f:
      if f.read().strip().startswith("python"):
        return parent
    with open(f"/proc/{parent}/task/{parent}/children") as f:
      children = [int(c) for c in f.read().split()]
  except OSError:
    return 0
  return find_python(children[0]) if children else 0


def thread_times(pid: int) -> dict[int, tuple[str, float]]:
  """Thread id -> (name, user + system CPU seconds)."""
  times = {}
  for tid in os.listdir(f"/proc/{pid}/task"):
    try:
      with open(f"/proc/{pid}/task/{tid}/stat") as f:
        stat = f.read()
    except OSError:  # the thread ended
      continue
    name = stat[stat.index("(") + 1:stat.rindex(")")]
    fields = stat[stat.rindex(")") + 2:].split()
    times[int(tid)] = (name, (int(fields[11]) + int(fields[12])) / CLOCK_TICKS)
  return times


def resident_gib(pid: int) -> float:
  with open(f"/proc/{pid}/status") as f:
    for line in f:
      if line.startswith("VmRSS:"):
        return int(line.split()[1]) / 2**20
  return 0.0


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--parent", type=int, required=True, help="the process, or a wrapper of it")
  parser.add_argument("--after-file", required=True, help="start once this file has a line")
  parser.add_argument("--window", type=float, default=10.0, help="seconds sampled")
  parser.add_argument("--top", type=int, default=8, help="thread names listed")
  parser.add_argument("--label", default="", help="copied into the output")
  args = parser.parse_args()
  while True:  # the first chunk's line, or the process's end
    if not os.path.exists(f"/proc/{args.parent}"):
      print(json.dumps({"label": args.label, "error": "the process ended before the file had a line"}))
      return
    if os.path.exists(args.after_file) and os.path.getsize(args.after_file) > 0:
      break
    time.sleep(0.5)
  pid = find_python(args.parent)
  if not pid:
    print(json.dumps({"label": args.label, "error": f"no python process under {args.parent}"}))
    return
  try:
    before, start = thread_times(pid), time.perf_counter()
    time.sleep(args.window)
    after, window = thread_times(pid), time.perf_counter() - start
    rss = resident_gib(pid)
  except OSError:
    print(json.dumps({"label": args.label, "error": "the process ended inside the window"}))
    return
  busy = Counter()
  for tid, (name, seconds) in after.items():
    busy[name] += seconds - before.get(tid, (name, 0.0))[1]
  print(json.dumps({
      "label": args.label, "window_s": round(window, 2), "threads": len(after),
      "cpu_s": round(sum(busy.values()), 2), "resident_gib": round(rss, 2),
      "busiest": {name: round(s, 2) for name, s in busy.most_common(args.top)}}))


if __name__ == "__main__":
  main()
