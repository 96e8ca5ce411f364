#!/usr/bin/env bash
# Server overhead at scale (docs/model.md §14): 16 worker processes of one thread on loopback share one
# `wave --passes 10` job cut into small segments, the paper's gains as reference. Each worker
# prints its own accounting when it stops (SIGTERM); this sums them and prints the time spent
# outside compute (claims, artefact downloads, deliveries) against the compute time, and the
# heartbeat time that ran beside the compute.
# Usage: bench/overhead.sh [workers] [segment_steps] [case]   (default: 16 300 kf)
# OGA_NICE=n starts the workers with `--nice n` (default 10, the worker's default; 0: the server's
# priority, so on this 2-core machine the server competes with 16 computing workers).
set -euo pipefail
cd "$(dirname "$0")/.."
workers=${1:-16}
steps=${2:-300}
case=${3:-kf}
cargo build --release --bins >/dev/null
python3 - "$workers" "$steps" "$case" <<'PY'
import glob, json, os, signal, subprocess, sys, tempfile, time, urllib.request
workers, steps, case = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
d = tempfile.mkdtemp()
spec = json.loads(subprocess.check_output(["target/release/oga-worker", "example", "wave", "--passes", "10"]))
spec["reference_gains"] = {"y": {"kp": 1.2, "kf": 0.9}, "z": {"kp": 1.8, "kf": 0.8}, "a": {"kp": 1.0, "kf": 0.9}}
spec["search"].update(case=case, segment_steps=steps)
srv = subprocess.Popen(["target/release/oga-server", "serve", "--bind", "127.0.0.1:0", "--db", os.path.join(d, "o.db"),
                        "--local-workers", "0", "--lease-secs", "60"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
url = srv.stdout.readline().split()[-1]
procs = []
try:
    for _ in range(100):
        try:
            urllib.request.urlopen(url + "/healthz"); break
        except Exception:
            time.sleep(0.1)
    for i in range(workers):
        log = open(os.path.join(d, f"w{i}.log"), "w")
        procs.append(subprocess.Popen(["target/release/oga-worker", "join", "--server", url, "--threads", "1", "--name", f"w{i}",
                                       "--nice", os.environ.get("OGA_NICE", "10")],
                                      stdout=subprocess.DEVNULL, stderr=log))
    t0 = time.time()
    req = urllib.request.Request(url + "/v1/jobs", data=json.dumps(spec).encode(), headers={"content-type": "application/json"})
    job = json.load(urllib.request.urlopen(req))
    for _ in range(36000):
        v = json.load(urllib.request.urlopen(url + "/v1/jobs/" + job["id"]))
        if v["status"] in ("done", "failed", "cancelled"):
            break
        time.sleep(0.2)
    wall = time.time() - t0
    assert v["status"] == "done", v
    rep = json.load(urllib.request.urlopen(url + "/v1/jobs/" + job["id"] + "/report"))
finally:
    for p in procs:
        p.send_signal(signal.SIGTERM)
    for p in procs:
        p.wait(timeout=60)
    srv.terminate(); srv.wait()
total = {}
for f in glob.glob(os.path.join(d, "w*.log")):
    for line in open(f):
        if " accounting " in line:
            for k, x in json.loads(line.split(" accounting ", 1)[1]).items():
                total[k] = total.get(k, 0) + x
outside = total["claim_s"] + total["fetch_s"] + total["deliver_s"]
seg = rep["segments"]
print(f"{workers} workers of 1 thread, wave --passes 10, case {case}, segment_steps {steps}: {seg['count']} segments "
      f"({seg['independent_boundaries']} independent, {seg['inner_seams']} inner), {int(total['tasks'])} tasks, wall {wall:.1f} s; "
      f"compute {total['compute_s']:.1f} s, outside compute {outside:.2f} s = {100 * outside / total['compute_s']:.2f} % "
      f"(claims {total['claim_s']:.2f} s, downloads {total['fetch_s']:.2f} s, deliveries {total['deliver_s']:.2f} s); "
      f"heartbeats beside the compute {total['heartbeat_s']:.2f} s; idle {total['idle_s']:.1f} s")
PY
