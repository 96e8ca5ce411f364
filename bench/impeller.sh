#!/usr/bin/env bash
# A real five-axis CAM program as its file is: LinuxCNC's impeller for its XYZAC
# table-rotary-tilting simulator (repository LinuxCNC/linuxcnc,
# configs/sim/axis/vismach/5axis/table-rotary-tilting/demos/impeller-7bl-xyzac.ngc; its licence
# is LinuxCNC's, so this repository holds no copy: give its path). `M428` (TCP on), `G93`,
# 3 decimals. Plans it on the built-in machine with the default path tolerance and a ball-end
# tool of radius 3 mm, and prints: the program's own inverse-time sum (Σ 1/F over its feed
# moves, read from the text by this script, not by OGA's reader) beside the planned cutting
# time, the rests and their causes, near stops, slow moves and what bounds them, the distance of
# the planned path from the programmed points, and REF with the profile's default gains.
# With RUN=1 it also runs the whole job (`oga-worker run`, case CASE, default kf, calibrated
# K*) and prints REF with K*, OGA and the improvement.
# Usage: bench/impeller.sh path/to/impeller-7bl-xyzac.ngc [first-lines]
set -euo pipefail
cd "$(dirname "$0")/.."
program=${1:?give the path of impeller-7bl-xyzac.ngc}
lines=${2:-}
cargo build --release -p oga-worker >/dev/null
python3 - "$program" "$lines" <<'PY'
import json, os, re, subprocess, sys, tempfile, time
path, lines = sys.argv[1], sys.argv[2]
W = "target/release/oga-worker"
text = open(path).read()
if lines:
    text = "\n".join(text.splitlines()[: int(lines)]) + "\n"
# The program's inverse-time sum, read from its text: every G1 line's F is 1/min of the move.
inverse_time, feed_moves, mode, g93 = 0.0, 0, None, False
for line in text.splitlines():
    code = line.split(";")[0]
    code = re.sub(r"\(.*?\)", "", code)
    if re.search(r"\bG93\b", code):
        g93 = True
    if re.search(r"\bG94\b", code):
        g93 = False
    m = re.search(r"\bG\s*0*([01])\b", code)
    if m:
        mode = m.group(1)
    f = re.search(r"F\s*([0-9.]+)", code)
    if mode == "1" and g93 and f and re.search(r"[XYZAC]\s*-?[0-9.]", code):
        inverse_time += 60.0 / float(f.group(1))
        feed_moves += 1
spec = json.loads(subprocess.check_output([W, "example", "wave", "--passes", "1"]))
spec["tool"] = {"torus_radius_mm": 0.0, "tube_radius_mm": 3.0}
spec["search"]["case"] = os.environ.get("CASE", "kf")
spec["search"]["preset"] = "paper"
spec["trajectory"] = {"program": {"format": "gcode", "text": text}}
with tempfile.TemporaryDirectory() as d:
    job = os.path.join(d, "impeller.json")
    json.dump(spec, open(job, "w"))
    t0 = time.time()
    sim = json.loads(subprocess.check_output([W, "simulate", job, "--json"]))
    elapsed = time.time() - t0
    t, plan = sim["trajectory"], sim["trajectory"]["plan"]
    print(f"program: {path}" + (f", first {lines} lines" if lines else ""))
    print(f"feed moves in inverse time: {feed_moves}, their sum of 1/F: {inverse_time:.1f} s ({inverse_time / 60:.2f} min)")
    print(f"planned: {t['samples']} samples, {t['duration_s']:.1f} s in all; cutting {plan['planned_cutting_s']:.1f} s "
          f"against {plan['programmed_cutting_s']:.1f} s programmed ({100 * (plan['planned_cutting_s'] / plan['programmed_cutting_s'] - 1):+.1f} %), "
          f"against the text's sum {100 * (plan['planned_cutting_s'] / inverse_time - 1):+.1f} %; planned and simulated in {elapsed:.1f} s")
    print(f"rests: {sum(plan['stops'].values())} ({', '.join(f'{k} {v}' for k, v in plan['stops'].items())}); "
          f"near stops inside blocks: {plan['near_stops']}; plunge samples not counted as cutting: {plan['plunge_samples']}")
    sm = plan["slow_moves"]
    print(f"moves over 10 % slower than programmed: {sm['count']} of {sm['moves']}, +{sm['extra_s']:.1f} s "
          f"({', '.join(f'{k} {v}' for k, v in sm['by_limit'].items())})")
    dev = plan["deviation"]
    print(f"planned path from the {dev['points']} programmed points: max {dev['max_um']:.2f} µm, mean {dev['mean_um']:.2f} µm; "
          f"tool axis max {dev['max_orientation_deg']:.4f}°, tolerance {plan['tolerance']}")
    ref = sim["ref"]
    print(f"REF with the default gains: mean |ε_C| {ref['mean_abs_um']:.3f} µm, p95 {ref['p95_abs_um']:.3f}, max {ref['max_abs_um']:.3f} µm")
    if os.environ.get("RUN"):
        t0 = time.time()
        r = json.loads(subprocess.check_output([W, "run", job, "--json"]))
        print(f"run (case {spec['search']['case']}, calibrated K*): REF {r['ref']['mean_abs_um']:.3f} µm → OGA "
              f"{r['oga']['mean_abs_um']:.3f} µm, {r['oga']['improvement_pct']:.2f} %, {r['oga']['violations']} violations, "
              f"{time.time() - t0:.0f} s (prepare {r['elapsed_s'].get('prepare', 0):.0f} s)")
PY
