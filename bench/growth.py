"""How the cost of a job grows with the part (the long-parts issue): LinuxCNC's impeller cut
after its first FIRST lines, for each FIRST in FIRSTS (default "130 2500 4510": about 1 and 10
minutes of machining, and the whole program), run offline on every core as bench/long-part.sh
runs it (ball end r 3 mm, kf, five tuned axes, `preset: paper`, horizon 75, calibrated K*;
bench/loopback.py, job_spec). Prints one row per length: minutes of machining, samples, wall
time and each phase's seconds per 10 000 samples, the calibration's evaluations, the search's
milliseconds per step, and the improvement against K*.
Usage: python3 bench/growth.py path/to/impeller-7bl-xyzac.ngc"""
import json, os, subprocess, sys, tempfile, time
import loopback

program = sys.argv[1]
root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
W = os.path.join(root, "target/release/oga-worker")
subprocess.run(["cargo", "build", "--release", "-q", "-p", "oga-worker"], cwd=root, check=True)

print("| lines | machining | samples | wall | per 10 000 samples: prepare / search / verify | K* evaluations | search ms per step | OGA against K* |")
print("|---|---|---|---|---|---|---|---|")
for first in os.environ.get("FIRSTS", "130 2500 4510").split():
    os.environ["FIRST"] = first
    spec = loopback.job_spec(W, program)
    with tempfile.TemporaryDirectory() as d:
        job = os.path.join(d, "job.json")
        json.dump(spec, open(job, "w"))
        t0 = time.time()
        r = json.loads(subprocess.check_output([W, "run", job, "--json"]))
        wall = time.time() - t0
    n = r["trajectory"]["samples"]
    e = r["elapsed_s"]
    per = lambda phase: 10_000 * e.get(phase, 0.0) / n
    steps = r["search"]["steps"]
    print(f"| {first} | {r['trajectory']['duration_s'] / 60:.1f} min | {n} | {wall:.0f} s | {per('prepare'):.1f} / {per('search'):.1f} / "
          f"{per('verify'):.1f} s | {(r['calibration'] or {}).get('evaluations', 0)} | "
          f"{1000 * e.get('search', 0.0) / max(steps, 1):.2f} | {r['oga']['improvement_pct']:.2f} % |", flush=True)
