#!/usr/bin/env bash
# A long real part optimised offline (the long-parts issue): LinuxCNC's impeller (give its path,
# see bench/impeller.sh) planned with the default path tolerance, ball end r 3 mm, case CASE
# (default kf) with all five axes tuned, preset PRESET (default paper), horizon HORIZON (default
# 75: the default 25 diverges on this part, docs/design/long-parts.md), calibrated K*, on every
# core (`oga-worker run`), ε_C against OBJECTIVE (default: the job's, `path`; or `chords`);
# MEMBERS=kf,kf_chords names the portfolio's searches (with PRESET=extended or robust).
# FIRST=n keeps the first n program lines; ANCHOR_EVERY, ANCHOR_STEPS and SEGMENT_STEPS set the seams
# (search options anchor_every, anchor_steps, segment_steps; default: the job's). Prints the wall time and its
# phases, the calibration's evaluations, REF with K* and OGA, the segments (independent,
# anchored, inner) and the samples searched again, the search's cost per step, and the windows of
# 1 000 samples where OGA loses most against REF (sums of |ε_C| over their cutting samples).
# SCHEDULE=file.json (or .csv) writes the schedule, REPORT=file the JSON report, JOB=file the job
# (bench/segments.py reads these three, the schedule as .json). Paths are the caller's.
# Usage: bench/long-part.sh path/to/impeller-7bl-xyzac.ngc
set -euo pipefail
program=$(realpath "${1:?give the path of impeller-7bl-xyzac.ngc}")
for v in SCHEDULE REPORT JOB; do
  if [ -n "${!v:-}" ]; then export "$v=$(realpath -m "${!v}")"; fi
done
cd "$(dirname "$0")/.."
cargo build --release -p oga-worker >/dev/null
python3 - "$program" <<'PY'
import json, os, subprocess, sys, tempfile, time
path = sys.argv[1]
W = "target/release/oga-worker"
text = open(path).read()
if os.environ.get("FIRST"):
    text = "\n".join(text.splitlines()[: int(os.environ["FIRST"])]) + "\n"
spec = json.loads(subprocess.check_output([W, "example", "wave", "--passes", "1"]))
spec["tool"] = {"torus_radius_mm": 0.0, "tube_radius_mm": 3.0}
spec["search"].update({
    "case": os.environ.get("CASE", "kf"),
    "preset": os.environ.get("PRESET", "paper"),
    "axes": ["x", "y", "z", "a", "c"],
    "horizon": int(os.environ.get("HORIZON", "75")),
})
if os.environ.get("OBJECTIVE"):
    spec["search"]["objective"] = os.environ["OBJECTIVE"]
if os.environ.get("MEMBERS"):
    spec["search"]["members"] = os.environ["MEMBERS"].split(",")
for option in ("anchor_every", "anchor_steps", "segment_steps"):
    if os.environ.get(option.upper()):
        spec["search"][option] = int(os.environ[option.upper()])
spec["trajectory"] = {"program": {"format": "gcode", "text": text}}
with tempfile.TemporaryDirectory() as d:
    job = os.path.join(d, "job.json")
    json.dump(spec, open(job, "w"))
    t0 = time.time()
    figures = os.path.join(d, "figures.json")
    keep = ["--schedule", os.environ["SCHEDULE"]] if os.environ.get("SCHEDULE") else []
    out = subprocess.check_output([W, "run", job, "--json", "--figures", figures] + keep)
    wall = time.time() - t0
    r = json.loads(out)
    f = json.load(open(figures))
if os.environ.get("REPORT"):
    open(os.environ["REPORT"], "wb").write(out)
if os.environ.get("JOB"):
    json.dump(spec, open(os.environ["JOB"], "w"))
s, e, c = r["segments"], r["elapsed_s"], r["calibration"] or {}
steps = r["search"]["steps"]
print(f"{r['trajectory']['samples']} samples ({r['trajectory']['cutting_samples']} cutting), case {spec['search']['case']}, "
      f"horizon {spec['search']['horizon']}, {r['search']['threads']} threads")
print(f"wall {wall:.0f} s ({wall / 60:.1f} min): prepare {e.get('prepare', 0):.0f} s (K*: {c.get('evaluations', 0)} evaluations, "
      f"{c.get('simulations', 0)} simulations), search {e.get('search', 0):.0f} s for {steps} steps "
      f"({1000 * e.get('search', 0) / max(steps, 1):.2f} ms per step), verify {e.get('verify', 0):.0f} s")
print(f"REF with K* {r['ref']['mean_abs_um']:.4f} µm → OGA {r['oga']['mean_abs_um']:.4f} µm: {r['oga']['improvement_pct']:.2f} % "
      f"({r['dense']['improvement_pct']:.2f} % against the planned path), {r['oga']['violations']} violations")
print(f"segments {s['count']}: {s['independent_boundaries']} independent, {s.get('anchored_seams', 0)} anchored "
      f"(residual {s.get('max_anchored_residual_nm')} nm), {s['inner_seams']} inner; {s['seam_steps']} of {steps} samples "
      f"searched again ({100 * s['seam_steps'] / max(steps, 1):.1f} %); {s.get('fallbacks', 0)} of "
      f"{s.get('safeguarded', 0)} whole pieces keep K* held (the search lost on them)")
kept = {}
for p in s.get("per_segment", []):
    if p.get("member"):
        kept[p["member"]] = kept.get(p["member"], 0) + 1
if kept:
    print("pieces kept per search: " + ", ".join(f"{m} {n}" for m, n in kept.items()))
h = r.get("held_out")
if h:
    print(f"held out on {len(h['cases'])} models: worst {h['worst_pct']:.2f} % ({h['worst_variant']}), "
          f"median {h['median_pct']:.2f} %; independent simulator {h['cases'][0]['improvement_pct']:.2f} %")
    sys.path.insert(0, "bench")
    import loopback
    print("\n".join(loopback.held_out_lines(h)))

# Where the schedule gains and loses: windows of 1 000 samples, OGA's |ε_C| sum against REF's.
n, win = len(f["eps_c_oga_um"]), 1000
rows = []
for a in range(0, n, win):
    ks = [k for k in range(a, min(a + win, n)) if f["cutting"][k]]
    if ks:
        ref = sum(abs(f["eps_c_ref_um"][k]) for k in ks)
        oga = sum(abs(f["eps_c_oga_um"][k]) for k in ks)
        rows.append((oga - ref, a, ref / len(ks), oga / len(ks), len(ks)))
worse = sum(1 for r_ in rows if r_[0] > 0)
loss = sum(r_[0] for r_ in rows if r_[0] > 0)
gain = -sum(r_[0] for r_ in rows if r_[0] < 0)
print(f"windows of {win} samples: OGA worse than REF in {worse} of {len(rows)}; their excess {loss / 1000:.2f} mm·samples "
      f"against {gain / 1000:.2f} gained in the others")
for d_, a, ref, oga, c in sorted(rows, reverse=True)[:5]:
    print(f"  samples {a}…{a + win}: REF {ref:.3f} µm → OGA {oga:.3f} µm ({c} cutting)")
PY
