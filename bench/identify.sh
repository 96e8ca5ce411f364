#!/usr/bin/env bash
# Identification benchmark (README "Machine identification"): a "true" machine that differs from
# the built-in profile (inertia, friction, load changed per axis) runs two recordings in
# simulation, `wave --passes 10` and the excitation moves of `oga-worker example excitation`;
# each trace is fitted from the built-in profile, clean and with sensor noise (a 20-bit encoder
# per motor revolution, current noise σ = 0.05 A and 1 mA quantisation). Prints, per trace and
# parameter, the true value, the fitted one, the error and whether the true value lies in the
# 95 % interval, and the wall time of each `identify`.
#
#   bash bench/identify.sh            (PASSES=10 by default)
set -euo pipefail
cd "$(dirname "$0")/.."
PASSES="${PASSES:-10}"
cargo build --release -q -p oga-worker
W="$PWD/target/release/oga-worker"
OUT="$(mktemp -d)"
trap 'rm -rf "$OUT"' EXIT
cd "$OUT"

"$W" profile show > base.json
python3 - <<'EOF'
import json
p = json.load(open("base.json"))
p["name"] = "truth"
for axis, inertia, viscous, coulomb, load in [
    ("y", 1.12, 1.6, 0.75, 0.3),
    ("z", 0.91, 2.0, 1.25, 4.6),
    ("a", 1.20, 0.5, 0.80, -0.4),
]:
    a = p["axes"][axis]
    a["inertia_kg_m2"] *= inertia
    a["viscous_nms_per_rad"] *= viscous
    a["coulomb_nm"] *= coulomb
    a["load_torque_nm"] = load
    # A heavier drive is stable for a smaller KP (docs/model.md §4): keep the range inside its bound.
    a["kp_range"][1] = round(a["kp_range"][1] * 0.85, 2)
json.dump(p, open("truth.json", "w"), indent=1)
EOF

"$W" example wave --passes "$PASSES" > wave.json
"$W" simulate wave.json --profile truth.json --trace wave.csv > /dev/null
for axis in y z a; do
  stroke=20; [ "$axis" = a ] && stroke=30
  "$W" example excitation --axis "$axis" --stroke "$stroke" --format json > "ex-$axis.json"
  "$W" simulate "ex-$axis.json" --profile truth.json --trace "ex-$axis.csv" > /dev/null
done

python3 - <<'EOF'
import csv, json, math, random
truth = json.load(open("truth.json"))
random.seed(1)
def noisy(src, dst):
    rows = list(csv.reader(open(src)))
    head = [h.lower() for h in rows[0]]
    out = [rows[0]]
    for r in rows[1:]:
        r = list(r)
        for i, h in enumerate(head):
            axis = h.split("_")[0]
            if "_sim_" in h and axis in truth["axes"]:
                t = truth["axes"][axis]["transmission"]
                count = (t["lead_mm"] if "lead_mm" in t else 2 * math.pi / t["gear_ratio"]) / 2**20
                r[i] = repr(round(float(r[i]) / count) * count)
            elif h.endswith("_current_a"):
                r[i] = repr(round((float(r[i]) + random.gauss(0, 0.05)) * 1000) / 1000)
        out.append(r)
    csv.writer(open(dst, "w", newline="")).writerows(out)
for name in ["wave"] + [f"ex-{a}" for a in "yza"]:
    noisy(f"{name}.csv", f"{name}-noisy.csv")
EOF

run() { # trace axes
  local start end
  start=$(date +%s.%N)
  "$W" identify "$1" --axis "$2" > "$1.fit.json" 2> "$1.log"
  end=$(date +%s.%N)
  echo "$1 $2 $(python3 -c "print(f'{$end - $start:.2f}')")" >> times.txt
}
: > times.txt
for t in wave wave-noisy; do run "$t.csv" y,z,a; done
for a in y z a; do run "ex-$a.csv" "$a"; run "ex-$a-noisy.csv" "$a"; done

python3 - <<'EOF'
import json
truth = json.load(open("truth.json"))
times = {l.split()[0]: float(l.split()[2]) for l in open("times.txt")}
print(f"{'trace':<20} {'axis':<4} {'parameter':<22} {'true':>11} {'fitted':>11} {'error':>9}  in 95 %   time")
for trace, t in times.items():
    fit = json.load(open(trace + ".fit.json"))
    for axis, a in fit["axes"].items():
        for e in a["estimates"]:
            field = e["parameter"]
            true = truth["axes"][axis][field]
            err = e["value"] - true
            rel = f"{100 * err / true:+.3f} %" if abs(true) > 1e-9 else f"{err:+.1e}"
            ci = e["ci95"]
            # Without noise the interval is round-off wide: whether it holds the truth is moot.
            clean = "noisy" not in trace
            inside = "-" if ci is None or clean else ("yes" if ci[0] <= true <= ci[1] else "NO")
            print(f"{trace:<20} {axis:<4} {field:<22} {true:>11.5g} {e['value']:>11.5g} {rel:>9}  {inside:<7} {t:5.2f} s")
        r = a["residuals"]
        unit, k = ("mrad", 1e3) if axis in "ac" else ("µm", 1e3)
        cur = "" if r["rms_current_a"] is None else f", current {r['rms_current_a']:.4f} A of {r['rms_measured_current_a']:.3f} A rms"
        print(f"{'':<20} {axis:<4} residual: position {k * r['rms_position']:.5f} {unit} of {k * r['rms_tracking_error']:.3f} {unit} rms tracking{cur}; {a['samples']} samples, {a['iterations']} iterations; warnings: {len(a['warnings'])}")
EOF
