#!/usr/bin/env bash
# The horizon N against the greedy search's myopia: `wave --passes N` (default 10), the paper's
# fixed gains as reference, one segment, for each case and N = 25 (default), 50, 100.
# Prints a Markdown table. Usage: bench/horizon.sh [passes] [cases...]
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p oga-worker >/dev/null
W=target/release/oga-worker
passes=${1:-10}
shift || true
cases=("${@:-kp kf both}")
tmp=$(mktemp -d)
$W example wave --passes "$passes" > "$tmp/wave.json"
echo "| part | case | N | REF mean µm | OGA mean µm | improvement % | violations | wall s |"
echo "|---|---|---|---|---|---|---|---|"
for c in ${cases[@]}; do
  for n in 25 50 100; do
    python3 - "$tmp/wave.json" "$tmp/job.json" "$c" "$n" <<'PY'
import json, sys
src, dst, case, n = sys.argv[1:]
s = json.load(open(src))
s["search"].update(case=case, horizon=int(n), segment_steps=10**6)
s["reference_gains"] = {"y": {"kp": 1.2, "kf": 0.9}, "z": {"kp": 1.8, "kf": 0.8}, "a": {"kp": 1.0, "kf": 0.9}}
json.dump(s, open(dst, "w"))
PY
    start=$(date +%s.%N)
    $W run "$tmp/job.json" --json > "$tmp/r.json"
    end=$(date +%s.%N)
    python3 - "$tmp/r.json" "$passes" "$c" "$n" "$start" "$end" <<'PY'
import json, sys
r = json.load(open(sys.argv[1])); p, c, n, t0, t1 = sys.argv[2:]
print(f"| wave --passes {p} | {c} | {n} | {r['ref']['mean_abs_um']:.3f} | {r['oga']['mean_abs_um']:.3f} | "
      f"{r['oga']['improvement_pct']:.1f} | {r['oga']['violations']} | {float(t1)-float(t0):.1f} |")
PY
  done
done
