#!/usr/bin/env bash
# Rounded programs (the real-programs issue): `wave --passes 1` written as APT and as G-code,
# exact (17 digits) and with every coordinate rounded to 6, 5, 4 and 3 decimals as posts write
# them, each read with the default path tolerance and run whole (`oga-worker run`, case `both`,
# calibrated K*). Prints one Markdown row per program: samples, planned cutting time, distance
# of the planned path from the programmed points, REF, OGA and the improvement, and each against
# the exact program of its format (samples %, REF %, improvement points).
# Usage: bench/rounding.sh [case]   (default both); DECIMALS="6 5 4 3" FORMATS="apt gcode" narrow.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p oga-worker >/dev/null
case=${1:-both}
python3 - "$case" <<'PY'
import json, os, re, subprocess, sys, tempfile
case = sys.argv[1]
W = "target/release/oga-worker"
spec = json.loads(subprocess.check_output([W, "example", "wave", "--passes", "1"]))
spec["search"]["case"] = case
decimals = os.environ.get("DECIMALS", "6 5 4 3").split()
formats = os.environ.get("FORMATS", "apt gcode").split()
number = re.compile(r"-?\d+(\.\d+)?(e-?\d+)?")

def rounded(text, fmt, d):
    """Every coordinate of the moves rounded to `d` decimals (G-code: X Y Z A C, not F)."""
    out = []
    for line in text.splitlines():
        if fmt == "apt" and line.startswith("GOTO/"):
            line = "GOTO/" + number.sub(lambda m: f"{float(m.group(0)):.{d}f}", line[5:])
        elif fmt == "gcode" and line.startswith(("G0 ", "G1 ")):
            head, _, feed = line.partition(" F")
            head = re.sub(r"(?<=[XYZAC])-?\d+(\.\d+)?(e-?\d+)?",
                          lambda m: f"{float(m.group(0)):.{d}f}", head)
            line = head + (" F" + feed if feed else "")
        out.append(line)
    return "\n".join(out) + "\n"

print(f"case `{case}`, calibrated K*, default path tolerance")
print()
print("| program | samples | planned cutting s | path from points max / mean µm | REF µm | OGA µm | improvement % | samples vs exact | REF vs exact | improvement vs exact |")
print("|---|---|---|---|---|---|---|---|---|---|")
with tempfile.TemporaryDirectory() as d:
    job = os.path.join(d, "job.json")
    json.dump(spec, open(job, "w"))
    for fmt in formats:
        exact_text = subprocess.check_output([W, "example", "wave", "--passes", "1", "--format", fmt], text=True)
        base = None
        # The exact program with its feed 0.3 % lower and higher: the path does not change, the
        # time law a little; how far the search's result moves with that is the spread any
        # change of the trajectory meets (the rows marked "spread").
        feed = re.compile(r"(FEDRAT/|F)3000(,MMPM)?")
        spread = [("exact, feed −0.3 % (spread)", feed.sub(lambda m: f"{m.group(1)}2991{m.group(2) or ''}", exact_text)),
                  ("exact, feed +0.3 % (spread)", feed.sub(lambda m: f"{m.group(1)}3009{m.group(2) or ''}", exact_text))]
        variants = [("exact", exact_text)] + spread + [
            (f"{d} decimals", rounded(exact_text, fmt, int(d))) for d in decimals]
        for label, text in variants:
            ext = "apt" if fmt == "apt" else "ngc"
            path = os.path.join(d, f"wave.{ext}")
            open(path, "w").write(text)
            r = json.loads(subprocess.check_output([W, "run", job, "--program", path, "--json"]))
            t = r["trajectory"]
            plan = t["plan"]
            row = (t["samples"], r["ref"]["mean_abs_um"], r["oga"]["improvement_pct"])
            if base is None:
                base = row
            name = f"{fmt} {label}"
            print(f"| {name} | {t['samples']} | {plan['planned_cutting_s']:.3f} | "
                  f"{plan['deviation']['max_um']:.2f} / {plan['deviation']['mean_um']:.2f} | "
                  f"{r['ref']['mean_abs_um']:.3f} | {r['oga']['mean_abs_um']:.3f} | {r['oga']['improvement_pct']:.2f} | "
                  f"{100 * (row[0] / base[0] - 1):+.2f} % | {100 * (row[1] / base[1] - 1):+.2f} % | "
                  f"{row[2] - base[2]:+.2f} |", flush=True)
PY
