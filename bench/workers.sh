#!/usr/bin/env bash
# Through the real server on loopback: `wave --passes N` (default 10), case kf, the paper's gains
# as reference (so the single prepare task does not dominate), with 1 worker and with 2 workers
# of one thread each. Prints the wall time of each and the ratio.
set -euo pipefail
cd "$(dirname "$0")/.."
passes=${1:-10}
cargo build --release --bins >/dev/null
python3 - "$passes" <<'PY'
import json, os, subprocess, sys, tempfile, time, urllib.request
passes = int(sys.argv[1])
spec = json.loads(subprocess.check_output(["target/release/oga-worker", "example", "wave", "--passes", str(passes)]))
spec["search"]["case"] = "kf"
spec["reference_gains"] = {"y": {"kp": 1.2, "kf": 0.9}, "z": {"kp": 1.8, "kf": 0.8}, "a": {"kp": 1.0, "kf": 0.9}}
body = json.dumps(spec).encode()
def run(workers):
    d = tempfile.mkdtemp()
    srv = subprocess.Popen(["target/release/oga-server", "serve", "--bind", "127.0.0.1:0", "--db", os.path.join(d, "b.db"),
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
        req = urllib.request.Request(url + "/v1/jobs", data=body, headers={"content-type": "application/json"})
        job = json.load(urllib.request.urlopen(req))
        while True:
            v = json.load(urllib.request.urlopen(url + "/v1/jobs/" + job["id"]))
            if v["status"] in ("done", "failed", "cancelled"):
                break
            time.sleep(0.2)
        wall = time.time() - t0
        rep = json.load(urllib.request.urlopen(url + "/v1/jobs/" + job["id"] + "/report"))
        return wall, v["status"], rep["oga"]["mean_abs_um"], rep["segments"]["seam_steps"]
    finally:
        srv.terminate(); srv.wait()
one = run(1)
two = run(2)
print(f"wave --passes {passes}, case kf, paper gains: 1 worker {one[0]:.1f} s ({one[1]}, OGA {one[2]:.3f} µm, {one[3]} seam samples); "
      f"2 workers {two[0]:.1f} s ({two[1]}, OGA {two[2]:.3f} µm); ratio {one[0]/two[0]:.2f}x")
PY
