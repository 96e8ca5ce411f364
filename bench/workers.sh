#!/usr/bin/env bash
# One job across machines (docs/model.md §12, §14): `wave --passes N` (default 10), the paper's gains as
# reference, for each case given (default: both kf), side by side in one run:
#   - `oga-worker run --threads 1` (the offline single thread, the same segment plan),
#   - the real server on loopback with 1 worker of one thread,
#   - the same with 2 workers of one thread each.
# Prints wall times, the ratios, OGA (the three schedules must be bit-identical), and the samples
# searched again at independent boundaries and at inner seams.
# Usage: bench/workers.sh [passes] [cases…]   e.g. bench/workers.sh 10 both kf
# OGA_RESTART=carry selects the restart point (default: the job's default).
# OGA_REPEAT=n runs the three n times, interleaved (offline, 1 worker, 2 workers, offline, …), so
# a drift of the machine's speed during the run touches all three alike; the ratios are those of
# the medians, and each round's ratios are printed too.
set -euo pipefail
cd "$(dirname "$0")/.."
passes=${1:-10}
shift || true
cases=${*:-both kf}
cargo build --release --bins >/dev/null
python3 - "$passes" $cases <<'PY'
import json, os, subprocess, sys, tempfile, time, urllib.request
passes, cases = int(sys.argv[1]), sys.argv[2:]
W = "target/release/oga-worker"
base = json.loads(subprocess.check_output([W, "example", "wave", "--passes", str(passes)]))
base["reference_gains"] = {"y": {"kp": 1.2, "kf": 0.9}, "z": {"kp": 1.8, "kf": 0.8}, "a": {"kp": 1.0, "kf": 0.9}}
if os.environ.get("OGA_RESTART"):
    base["search"]["restart"] = os.environ["OGA_RESTART"]

def offline(spec, d):
    path = os.path.join(d, "job.json")
    json.dump(spec, open(path, "w"))
    t0 = time.time()
    out = subprocess.check_output([W, "run", path, "--threads", "1", "--json", "--schedule", os.path.join(d, "offline.csv")])
    return time.time() - t0, json.loads(out), open(os.path.join(d, "offline.csv")).read()

def served(spec, workers, d):
    srv = subprocess.Popen(["target/release/oga-server", "serve", "--bind", "127.0.0.1:0", "--db", os.path.join(d, f"b{workers}.db"),
                            "--local-workers", str(workers), "--worker-threads", "1", "--lease-secs", "30"],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    url = srv.stdout.readline().split()[-1]
    try:
        for _ in range(100):
            try:
                urllib.request.urlopen(url + "/healthz"); break
            except Exception:
                time.sleep(0.1)
        t0 = time.time()
        req = urllib.request.Request(url + "/v1/jobs", data=json.dumps(spec).encode(), headers={"content-type": "application/json"})
        job = json.load(urllib.request.urlopen(req))
        for _ in range(36000):
            v = json.load(urllib.request.urlopen(url + "/v1/jobs/" + job["id"]))
            if v["status"] in ("done", "failed", "cancelled"):
                break
            time.sleep(0.1)
        wall = time.time() - t0
        assert v["status"] == "done", v
        rep = json.load(urllib.request.urlopen(url + "/v1/jobs/" + job["id"] + "/report"))
        csv = urllib.request.urlopen(urllib.request.Request(url + "/v1/jobs/" + job["id"] + "/schedule", headers={"accept": "text/csv"})).read().decode()
        return wall, rep, csv
    finally:
        srv.terminate(); srv.wait()

repeat = int(os.environ.get("OGA_REPEAT", "1"))
median = lambda xs: sorted(xs)[len(xs) // 2] if len(xs) % 2 else 0.5 * sum(sorted(xs)[len(xs) // 2 - 1:len(xs) // 2 + 1])
for case in cases:
    spec = json.loads(json.dumps(base))
    spec["search"]["case"] = case
    rounds = []
    for i in range(repeat):
        d = tempfile.mkdtemp()
        t_off, r_off, s_off = offline(spec, d)
        t1, r1, s1 = served(spec, 1, d)
        t2, r2, s2 = served(spec, 2, d)
        rounds.append((t_off, t1, t2))
        same = "bit-identical" if s_off == s1 == s2 else "DIFFERENT"
        robust = "identical" if r_off["robustness"] == r1["robustness"] == r2["robustness"] else "DIFFERENT"
        print(f"  {case} round {i + 1} ({d}): offline {t_off:.1f} s, 1 worker {t1:.1f} s, 2 workers {t2:.1f} s; "
              f"{t1 / t2:.2f}x, {t_off / t2:.2f}x; schedules {same}, robustness {robust}", flush=True)
    t_off, t1, t2 = (median([r[i] for r in rounds]) for i in range(3))
    seg = r2["segments"]
    print(f"wave --passes {passes}, case {case}, paper gains, restart {r2['restart']['kind']}, "
          f"median of {repeat}: "
          f"offline 1 thread {t_off:.1f} s, 1 worker {t1:.1f} s, 2 workers {t2:.1f} s; "
          f"2 workers vs 1 worker {t1 / t2:.2f}x, vs offline {t_off / t2:.2f}x; "
          f"OGA {r2['oga']['mean_abs_um']:.3f} µm ({r2['oga']['improvement_pct']:.1f} %); "
          f"{seg['count']} segments ({seg['independent_boundaries']} independent boundaries, {seg['inner_seams']} inner seams), "
          f"samples searched again {seg['seam_steps']}, independent share {seg['independent_share']:.3f}, "
          f"largest residual {seg['max_independent_residual_nm']} nm; prepare {r_off['elapsed_s']['prepare']:.1f} s of the offline run")
PY
