#!/usr/bin/env bash
# Our SDF training step (the `sdf` bench) against the same step in PyTorch on this CPU (flush-denormal on, its
# fastest setting), at 1 and 2 threads: ROUNDS interleaved rounds (burn 1, torch 1, burn 2, torch 2), medians,
# and the ratio burn/torch, which must be at least 0.5 at both thread counts (exit 1 otherwise). Run it on a
# quiet machine: it warns when PyTorch's 1-thread run did not get a whole core.
# Usage: scripts/sdf-vs-pytorch.sh [ROUNDS]   (default 3)
# SDF_BENCH_CMD replaces `cargo bench --bench sdf --` (it gets `--json --threads N` appended and must print
# a {"framework":"burn",...,"steps_per_second":X} line); TORCH_VENV (default /work/venv-torch) is the venv
# with the pinned PyTorch; TORCH_STEPS / TORCH_WARMUP (default 40 / 5, as the bench) its step counts.
set -euo pipefail
rounds=${1:-3}
case $rounds in '' | *[!0-9]* | 0) echo "usage: $0 [ROUNDS >= 1]" >&2; exit 2 ;; esac
here=$(cd "$(dirname "$0")" && pwd)
venv=${TORCH_VENV:-/work/venv-torch}
py=$venv/bin/python
if ! "$py" -c 'import torch' 2>/dev/null; then
  cat >&2 <<EOF
No PyTorch venv at $venv. Make it (about 5.4 GB: the PyPI wheel pulls the CUDA wheels too) with:
  python3 -m venv $venv
  $venv/bin/pip install -r $here/torch-sdf-step.requirements.txt
EOF
  exit 2
fi
steps=${TORCH_STEPS:-40}
warmup=${TORCH_WARMUP:-5}
if [ -z "${SDF_BENCH_CMD:-}" ]; then
  # Build first so no round times the compiler.
  (cd "$here/.." && cargo bench --bench sdf --no-run) >&2
fi
load_start=$(cut -d' ' -f1 /proc/loadavg 2>/dev/null || echo '?')
results=$(mktemp)
trap 'rm -f "$results"' EXIT

burn() {
  local out line
  if [ -n "${SDF_BENCH_CMD:-}" ]; then
    out=$(eval "$SDF_BENCH_CMD --json --threads $1")
  else
    out=$(cd "$here/.." && cargo bench --bench sdf -- --json --threads "$1")
  fi
  line=$(grep -F '"framework":"burn"' <<<"$out" | tail -n 1) || true
  if [ -z "$line" ]; then
    printf 'the bench printed no burn JSON line at %s thread(s):\n%s\n' "$1" "$out" >&2
    exit 1
  fi
  echo "$line"
}

for round in $(seq "$rounds"); do
  for threads in 1 2; do
    line=$(burn "$threads")
    echo "round $round: $line" >&2
    echo "$line" >>"$results"
    line=$("$py" "$here/torch-sdf-step.py" --threads "$threads" --steps "$steps" --warmup "$warmup")
    echo "round $round: $line" >&2
    echo "$line" >>"$results"
  done
done

"$py" - "$results" "$load_start" "$(cut -d' ' -f1 /proc/loadavg 2>/dev/null || echo '?')" <<'PY'
import json, statistics, sys

MIN_RATIO = 0.5
runs = [json.loads(line) for line in open(sys.argv[1]) if line.strip()]
def rates(framework, threads):
    return [r["steps_per_second"] for r in runs if r["framework"] == framework and r["threads"] == threads]
print(f'{"threads":>7} {"burn steps/s":>22} {"torch steps/s":>22} {"burn/torch":>10}')
failed = False
for threads in (1, 2):
    burn, torch = rates("burn", threads), rates("pytorch", threads)
    ratio = statistics.median(burn) / statistics.median(torch)
    failed |= ratio < MIN_RATIO
    cell = lambda v: f"{statistics.median(v):.2f} [{min(v):.2f}-{max(v):.2f}]"
    print(f"{threads:>7} {cell(burn):>22} {cell(torch):>22} {ratio:>10.2f}")
print(f"medians of {len(rates('burn', 1))} interleaved rounds [min-max]; the ratio must be at least {MIN_RATIO}")
print(f"load average {sys.argv[2]} at the start, {sys.argv[3]} at the end")
# A 1-thread job that gets less than 90 % of a core shared it; PyTorch's 2-thread OpenMP barriers then
# collapse far more than burn does, so a busy machine flatters the 2-thread ratio.
busy = [r["cpu_over_wall"] for r in runs if r["framework"] == "pytorch" and r["threads"] == 1]
if statistics.median(busy) < 0.9:
    print(f"WARNING: the CPU was shared (PyTorch 1-thread CPU/wall {statistics.median(busy):.2f}); "
          "rerun on a quiet machine", file=sys.stderr)
if failed:
    print(f"FAIL: burn is below {MIN_RATIO} of PyTorch", file=sys.stderr)
sys.exit(1 if failed else 0)
PY
