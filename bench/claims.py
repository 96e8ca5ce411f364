"""Claim throughput of the server on loopback: 32 concurrent fake workers claim until the queue is
empty (each claim is one UPDATE … RETURNING in BEGIN IMMEDIATE). Prints claims/s and errors.
Usage: python3 bench/claims.py [jobs]   (default 2000 queued prepare tasks)"""
import json, os, subprocess, sys, tempfile, threading, time, urllib.error, urllib.request

jobs = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
root = os.path.join(os.path.dirname(__file__), "..")
d = tempfile.mkdtemp()
srv = subprocess.Popen([os.path.join(root, "target/release/oga-server"), "serve", "--bind", "127.0.0.1:0",
                        "--db", os.path.join(d, "c.db"), "--lease-secs", "600"],
                       stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
url = srv.stdout.readline().split()[-1]
try:
    for _ in range(100):
        try:
            urllib.request.urlopen(url + "/healthz"); break
        except Exception:
            time.sleep(0.1)
    spec = {"machine": {"builtin": "mikron-ucp710"}, "tool": {"torus_radius_mm": 0.0, "tube_radius_mm": 5.0},
            "trajectory": {"setpoints": {"samples": [[0, 0, 0, 0, 0], [0, 0.1, 0, 0, 0]]}}}
    body = json.dumps(spec).encode()
    for i in range(jobs):
        urllib.request.urlopen(urllib.request.Request(url + "/v1/jobs", data=body, headers={"content-type": "application/json", "idempotency-key": f"c{i}"}))
    # The server's one worker protocol, from its own document.
    doc = json.load(urllib.request.urlopen(url + "/v1/openapi.json"))
    protocol = doc["components"]["schemas"]["ClaimRequest"]["properties"]["protocol"]["minimum"]
    claimed, errors, lock = [0], [0], threading.Lock()
    def worker(n):
        claim = json.dumps({"worker": f"fake-{n}", "host": "bench", "protocol": protocol}).encode()
        deadline = time.time() + 120
        while time.time() < deadline:
            try:
                r = urllib.request.urlopen(urllib.request.Request(url + "/v1/leases", data=claim, headers={"content-type": "application/json"}))
                if r.status == 204:
                    return
                with lock:
                    claimed[0] += 1
            except urllib.error.URLError:
                with lock:
                    errors[0] += 1
    threads = [threading.Thread(target=worker, args=(n,)) for n in range(32)]
    t0 = time.time()
    for t in threads: t.start()
    for t in threads: t.join()
    dt = time.time() - t0
    print(f"32 concurrent fake workers: {claimed[0]} claims in {dt:.2f} s = {claimed[0]/dt:.0f} claims/s, {errors[0]} errors")
finally:
    srv.terminate(); srv.wait()
