#!/usr/bin/env bash
# The search against the 6 ms chords against the search against the planned path (search option
# `objective`, the robust-schedules issue, item 0): `oga-worker run` on each part with calibrated
# K*, once per objective, and every figure against the planned path (the report's `dense`), REF
# and OGA in µm, the chords' figure beside it, the held-out worst and median, and the wall time.
# Usage: bench/objective.sh [case] [part ...]   case: kf | both (default kf);
#        parts: wave1 wave10 cone1 (default: wave1 cone1)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p oga-worker
W=target/release/oga-worker
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
c=${1:-kf}
shift || true
parts=("${@:-wave1 cone1}")
echo "| part | case | objective | REF → OGA against the path | improvement against the path | against the chords | held-out worst (median), against the objective | wall s |"
echo "|---|---|---|---|---|---|---|---|"
for part in ${parts[*]}; do
  case $part in
    wave*) $W example wave --passes "${part#wave}" > "$tmp/part.json" ;;
    cone*) $W example cone --passes "${part#cone}" > "$tmp/part.json" ;;
    *) echo "unknown part $part" >&2; exit 2 ;;
  esac
  for objective in chords path; do
    python3 - "$tmp/part.json" "$tmp/job.json" "$c" "$objective" <<'PY'
import json, sys
src, dst, case, objective = sys.argv[1:]
s = json.load(open(src))
s["search"]["case"] = case
s["search"]["objective"] = objective
json.dump(s, open(dst, "w"))
PY
    start=$(date +%s.%N)
    $W run "$tmp/job.json" --json > "$tmp/r-$objective.json"
    end=$(date +%s.%N)
    python3 - "$tmp" "$objective" "$part" "$c" "$start" "$end" <<'PY'
import json, sys
tmp, objective, part, case, t0, t1 = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], float(sys.argv[5]), float(sys.argv[6])
r = json.load(open(f"{tmp}/r-{objective}.json"))
d, h = r["dense"], r["held_out"]
if objective == "chords":
    chords = f"{r['oga']['improvement_pct']:.2f} %"
else:
    chords = f"{d['chords']['improvement_pct']:.2f} %" if d.get("chords") else "–"
print(f"| {part} | {case} | {objective} | {d['ref']['mean_abs_um']:.3f} → {d['oga']['mean_abs_um']:.3f} µm | "
      f"**{d['improvement_pct']:.2f} %** | {chords} | {h['worst_pct']:.2f} % ({h['median_pct']:.2f} %) | {t1 - t0:.1f} |")
PY
  done
done
