#!/usr/bin/env bash
# Robustness to model error (README): `oga-worker run` on `wave --passes N` (default 1) for the
# cases kp, kf, both with the paper's gains as reference, and the report's replay of K* and the
# schedule on 12 perturbed models (inertia ±10 %, Coulomb and viscous friction ±20 %, current-loop
# lag ±20 %, one at a time, and 4 seeded random combinations).
# Usage: bench/robustness.sh [passes]
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p oga-worker
W=target/release/oga-worker
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
$W example wave --passes "${1:-1}" > "$tmp/wave.json"
echo "| case | nominal % | worst % (model) | median % | worst / nominal | most harmful |"
echo "|---|---|---|---|---|---|"
for c in kp kf both; do
  python3 - "$tmp/wave.json" "$tmp/job.json" "$c" <<'PY'
import json, sys
src, dst, case = sys.argv[1:]
s = json.load(open(src))
s["search"]["case"] = case
s["reference_gains"] = {"y": {"kp": 1.2, "kf": 0.9}, "z": {"kp": 1.8, "kf": 0.8}, "a": {"kp": 1.0, "kf": 0.9}}
json.dump(s, open(dst, "w"))
PY
  $W run "$tmp/job.json" --json > "$tmp/r.json"
  python3 - "$tmp/r.json" "$c" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))["robustness"]
print(f"| {sys.argv[2]} | {r['nominal_pct']:.1f} | {r['worst_pct']:.1f} ({r['worst_case']}) | {r['median_pct']:.1f} | {r['worst_share']:.2f} | {r['most_harmful']} |")
PY
done
