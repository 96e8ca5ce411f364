#!/usr/bin/env bash
# Runs `oga-worker run` on the five-axis `cone --passes N` (docs/model.md §11, default 1 contour) for
# the cases kp, kf and both with all five axes tuned, once with the calibrated K* as reference
# and once with the profile's default gains as the job's reference gains, and prints a Markdown
# table: REF → OGA, improvement, violations, limit exceedances (OGA vs REF, samples), the
# combinations per step, the evaluator that ran (with its measured gap to the exact search),
# the wall time and the search's ms per step on this machine.
# Usage: bench/cone.sh [contours]   REFS="calibrated default", CASES="kp kf both" to narrow.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p oga-worker >/dev/null
W=target/release/oga-worker
tmp=$(mktemp -d)
n=${1:-1}
$W example cone --passes "$n" > "$tmp/cone.json"
echo "| reference | case | REF mean µm | OGA mean µm | improvement % | violations | limit exceedances OGA / REF | combinations/step | evaluator (measured gap) | wall s (prepare + search + verify) | search ms/step |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
for ref in ${REFS:-calibrated default}; do
  for c in ${CASES:-kp kf both}; do
    python3 - "$tmp/cone.json" "$tmp/job.json" "$c" "$ref" <<'PY'
import json, sys
src, dst, case, ref = sys.argv[1:]
s = json.load(open(src))
s["search"]["case"] = case
if ref == "default":
    # The profile's default gains of every axis, as the job's reference gains.
    s["reference_gains"] = {"x": {"kp": 1.2, "kf": 0.9}, "y": {"kp": 1.2, "kf": 0.9},
                            "z": {"kp": 1.8, "kf": 0.8}, "a": {"kp": 1.0, "kf": 0.9},
                            "c": {"kp": 1.0, "kf": 0.9}}
json.dump(s, open(dst, "w"))
PY
    start=$(date +%s.%N)
    $W run "$tmp/job.json" --json > "$tmp/report.json"
    end=$(date +%s.%N)
    python3 - "$tmp/report.json" "$ref" "$c" "$start" "$end" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
ref, case, t0, t1 = sys.argv[2], sys.argv[3], float(sys.argv[4]), float(sys.argv[5])
s, e = r["search"], r["elapsed_s"]
ex = lambda x: sum(x.values())
ev = s["evaluator"]
a = s.get("approximation")
if a:
    ev += f" ({a['differing_choices']} of {a['steps']} choices differ, {a['missed_reduction_pct']:.2f} % missed)"
print(f"| {ref} | {case} | {r['ref']['mean_abs_um']:.3f} | {r['oga']['mean_abs_um']:.3f} | "
      f"{r['oga']['improvement_pct']:.1f} | {r['oga']['violations']} | "
      f"{ex(r['oga']['limit_exceedances'])} / {ex(r['ref_limit_exceedances'])} | {s['combinations_per_step']} | {ev} | "
      f"{t1 - t0:.1f} ({e['prepare']:.1f} + {e['search']:.1f} + {e['verify']:.1f}) | "
      f"{1000 * e['search'] / max(s['steps'], 1):.1f} |")
PY
  done
done
