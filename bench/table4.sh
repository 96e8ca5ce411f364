#!/usr/bin/env bash
# Runs `oga-worker run` on `wave --passes 1` and `--passes 10` for the cases kp, kf, both, once
# with the calibrated K* as reference and once with the paper's fixed gains as the job's
# reference gains, and prints a Markdown table to set beside the paper's Table 4.
# Each job runs with its default segment plan (independent segments at the links, docs/model.md §12);
# `restart: carry` runs as one segment (the old exact search with gains carried over).
# Usage: bench/table4.sh [passes...]   (default: 1 10)
# RESTARTS="prepass reference carry" picks the restart points compared (default: prepass);
# REFS="calibrated paper" the reference gains (default: both); CASES="kp kf both" the cases
# (default: all three); PRESET=paper|extended the search preset (default: the job's default).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p oga-worker >/dev/null
W=target/release/oga-worker
tmp=$(mktemp -d)
passes=("${@:-1 10}")
restarts=(${RESTARTS:-prepass})
refs=(${REFS:-calibrated paper})
cases=(${CASES:-kp kf both})
echo "| part | reference | restart | case | preset (searches kept) | REF mean µm | held at restart µm | OGA mean µm | improvement % | violations | segments (independent) | wall s (prepare + search) |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|"
for p in ${passes[@]}; do
  $W example wave --passes "$p" > "$tmp/wave.json"
  for ref in ${refs[@]}; do
    for restart in ${restarts[@]}; do
      for c in ${cases[@]}; do
        python3 - "$tmp/wave.json" "$tmp/job.json" "$c" "$ref" "$restart" "${PRESET:-}" <<'PY'
import json, sys
src, dst, case, ref, restart, preset = sys.argv[1:]
s = json.load(open(src))
s["search"]["case"] = case
if preset:
    s["search"]["preset"] = preset
s["search"]["restart"] = restart
if restart == "carry":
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
e, s, h = r["elapsed_s"], r["segments"], r["restart"]
preset = r["search"]["preset"]
if r["search"]["searches_per_segment"] > 1:
    kept = [x.get("member") for x in s["per_segment"]]
    preset += " (" + ", ".join(f"{m} {kept.count(m)}" for m in dict.fromkeys(kept)) + ")"
print(f"| wave --passes {p} | {ref} | {h['kind']} | {c} | {preset} | {r['ref']['mean_abs_um']:.3f} | {h['held_mean_abs_um']:.3f} | "
      f"{r['oga']['mean_abs_um']:.3f} | {r['oga']['improvement_pct']:.1f} | {r['oga']['violations']} | "
      f"{s['count']} ({s['independent_boundaries']}) | {float(t1)-float(t0):.1f} ({e['prepare']:.1f} + {e['search']:.1f}) |")
PY
      done
    done
  done
done
rm -rf "$tmp"
