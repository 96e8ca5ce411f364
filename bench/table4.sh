#!/usr/bin/env bash
# Runs `oga-worker run` on `wave --passes 1` and `--passes 10` for the cases kp, kf, both, once
# with the calibrated K* as reference and once with the paper's fixed gains as the job's
# reference gains, and prints a Markdown table to set beside the paper's Table 4.
# Each job runs as one segment (the exact receding-horizon search); bench/workers.sh measures
# the distributed, segmented run.
# Usage: bench/table4.sh [passes...]   (default: 1 10)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p oga-worker >/dev/null
W=target/release/oga-worker
tmp=$(mktemp -d)
passes=("${@:-1 10}")
echo "| part | reference | case | REF mean µm | OGA mean µm | improvement % | violations | wall s (prepare + search) |"
echo "|---|---|---|---|---|---|---|---|"
for p in ${passes[@]}; do
  $W example wave --passes "$p" > "$tmp/wave.json"
  for ref in calibrated paper; do
    for c in kp kf both; do
      python3 - "$tmp/wave.json" "$tmp/job.json" "$c" "$ref" <<'PY'
import json, sys
src, dst, case, ref = sys.argv[1:]
s = json.load(open(src))
s["search"]["case"] = case
s["search"]["segment_steps"] = 10**6  # one segment: the exact search, no seams
if ref == "paper":
    s["reference_gains"] = {"y": {"kp": 1.2, "kf": 0.9}, "z": {"kp": 1.8, "kf": 0.8}, "a": {"kp": 1.0, "kf": 0.9}}
json.dump(s, open(dst, "w"))
PY
      start=$(date +%s.%N)
      $W run "$tmp/job.json" --json > "$tmp/r.json"
      end=$(date +%s.%N)
      python3 - "$tmp/r.json" "$p" "$ref" "$c" "$start" "$end" <<'PY'
import json, sys
r = json.load(open(sys.argv[1])); p, ref, c, t0, t1 = sys.argv[2:]
e = r["elapsed_s"]
print(f"| wave --passes {p} | {ref} | {c} | {r['ref']['mean_abs_um']:.3f} | {r['oga']['mean_abs_um']:.3f} | "
      f"{r['oga']['improvement_pct']:.1f} | {r['oga']['violations']} | {float(t1)-float(t0):.1f} ({e['prepare']:.1f} + {e['search']:.1f}) |")
PY
    done
  done
done
rm -rf "$tmp"
