#!/usr/bin/env bash
# What a schedule keeps on the held-out models (engine::heldout; the robust-schedules issue):
# `oga-worker run` on `wave --passes 1`, `wave --passes 10` and `cone --passes 1` with calibrated
# K*, cases kf and both, and per job the nominal improvement beside the held-out one on every
# model (the independent simulator first), REF and OGA in µm, and the wall time.
# Usage: [PRESETS="paper extended robust"] [CASES="kf both"] bench/heldout.sh [part ...]
#        parts: wave1 wave10 cone1 (default: all three); PRESETS: the search presets side by
#        side (default: the job's default); CASES (default: kf both); MEMBERS_KP, MEMBERS_KF,
#        MEMBERS_BOTH: the portfolio of that case (search.members, comma-separated; default: the
#        preset's; not with `paper`, which runs one search)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p oga-worker
W=target/release/oga-worker
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
parts=("${@:-wave1 wave10 cone1}")
presets=(${PRESETS:-default})
echo "| part | case | preset | nominal | independent simulator | held-out worst (model) | held-out median | lost motion: floor, at most possible, OGA's share of it | worst share of what a model allows (model) | wall s |"
echo "|---|---|---|---|---|---|---|---|---|---|"
for part in ${parts[*]}; do
  case $part in
    wave*) $W example wave --passes "${part#wave}" > "$tmp/part.json" ;;
    cone*) $W example cone --passes "${part#cone}" > "$tmp/part.json" ;;
    *) echo "unknown part $part" >&2; exit 2 ;;
  esac
  for c in ${CASES:-kf both}; do
  for preset in ${presets[*]}; do
    python3 - "$tmp/part.json" "$tmp/job.json" "$c" "$preset" <<'PY'
import json, os, sys
src, dst, case, preset = sys.argv[1:]
s = json.load(open(src))
s["search"]["case"] = case
if preset != "default":
    s["search"]["preset"] = preset
members = os.environ.get("MEMBERS_" + case.upper())
if members and s["search"].get("preset", "extended") != "paper":
    s["search"]["members"] = members.split(",")
json.dump(s, open(dst, "w"))
PY
    start=$(date +%s.%N)
    $W run "$tmp/job.json" --json > "$tmp/r.json"
    end=$(date +%s.%N)
    python3 - "$tmp/r.json" "$part" "$c" "$start" "$end" <<'PY'
import json, os, sys
r = json.load(open(sys.argv[1]))
part, case, t0, t1 = sys.argv[2], sys.argv[3], float(sys.argv[4]), float(sys.argv[5])
h = r["held_out"]
first = h["cases"][0]
# The model whose floor (every motor on its setpoint, engine::heldout::floor_um) is highest.
if any(c.get("floor_um") is None for c in h["cases"]) or h.get("worst_share_of_possible") is None:
    sys.exit("the report has no held-out floors or share of what a model allows: an oga-worker before 3907569?")
lm = max(h["cases"], key=lambda c: c["floor_um"])
p = h["worst_share_of_possible"]
ceiling = 100.0 * (1.0 - lm["floor_um"] / lm["ref_mean_abs_um"])
preset = r['search']['preset']
if r["search"].get("members") and os.environ.get("MEMBERS_" + case.upper()):
    preset += " (" + ", ".join(r["search"]["members"]) + ")"
print(f"| {part} | {case} | {preset} | {r['ref']['mean_abs_um']:.3f} → {r['oga']['mean_abs_um']:.3f} µm, "
      f"{h['nominal_pct']:.2f} % | {first['ref_mean_abs_um']:.3f} → {first['oga_mean_abs_um']:.3f} µm, "
      f"{first['improvement_pct']:.2f} % | {h['worst_pct']:.2f} % ({h['worst_variant']}) | "
      f"{h['median_pct']:.2f} % | {lm['floor_um']:.3f} µm, {ceiling:.2f} %, "
      f"{100.0 * lm['improvement_pct'] / ceiling if ceiling > 0 else float('nan'):.0f} % | "
      f"{100.0 * p['share']:.1f} % ({p['variant']}) | {t1 - t0:.1f} |")
for c in h["cases"]:
    print(f"|  |  |  | {c['variant']} | {c['ref_mean_abs_um']:.3f} → {c['oga_mean_abs_um']:.3f} µm | "
          f"{c['improvement_pct']:.2f} % | floor {c['floor_um']:.4f} µm |  |  |  |", file=sys.stderr)
PY
  done
  done
done
