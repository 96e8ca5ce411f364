"""Claim throughput of the server on loopback: 32 concurrent fake workers claim until the queue is
empty. Run on each backend side by side: SQLite (one writer, BEGIN IMMEDIATE), PostgreSQL
(claims FOR UPDATE SKIP LOCKED), and two servers sharing one PostgreSQL database (the fake workers
split between them). Prints claims/s and errors for each.
Usage: python3 bench/claims.py [jobs] [postgres-cluster-url]
  jobs: queued prepare tasks per run (default 2000); without a cluster URL, .ci/postgres.sh
  starts a throw-away one (and this script stops it)."""
import json, os, subprocess, sys, tempfile, threading, time, urllib.error, urllib.request
import loopback

jobs = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
server_bin = os.path.join(root, "target/release/oga-server")
WORKERS = 32


def cluster():
    """A PostgreSQL cluster URL and the command that stops it (None when given)."""
    if len(sys.argv) > 2:
        return sys.argv[2], None
    out = subprocess.run(["bash", os.path.join(root, ".ci/postgres.sh")], check=True,
                         capture_output=True, text=True).stdout.splitlines()
    return out[0], out[1]


def fresh_database(url, name):
    subprocess.run(["psql", "-q", url, "-c", f"DROP DATABASE IF EXISTS {name} WITH (FORCE)",
                    "-c", f"CREATE DATABASE {name}"], check=True, capture_output=True)
    return url.rsplit("/", 1)[0] + "/" + name


def start_server(db):
    return loopback.start_server(server_bin, "--db", db, "--lease-secs", "600")


def run(label, urls):
    spec = {"machine": {"builtin": "mikron-ucp710"}, "tool": {"torus_radius_mm": 0.0, "tube_radius_mm": 5.0},
            "trajectory": {"setpoints": {"samples": [[0, 0, 0, 0, 0], [0, 0.1, 0, 0, 0]]}},
            # The one moving axis named with its gains: no calibrate tasks, one prepare task a job.
            "search": {"axes": ["y"]}, "reference_gains": {"y": {"kp": 1.0, "kf": 0.5}}}
    body = json.dumps(spec).encode()
    for i in range(jobs):
        urllib.request.urlopen(urllib.request.Request(
            urls[i % len(urls)] + "/v1/jobs", data=body,
            headers={"content-type": "application/json", "idempotency-key": f"c{i}"}))
    # The server's one worker protocol, from its own document.
    doc = json.load(urllib.request.urlopen(urls[0] + "/v1/openapi.json"))
    protocol = doc["components"]["schemas"]["ClaimRequest"]["properties"]["protocol"]["minimum"]
    claimed, errors, lock = [0], [0], threading.Lock()

    def worker(n):
        url = urls[n % len(urls)]
        claim = json.dumps({"worker": f"fake-{n}", "host": "bench", "protocol": protocol}).encode()
        deadline = time.time() + 120
        while time.time() < deadline:
            try:
                r = urllib.request.urlopen(urllib.request.Request(
                    url + "/v1/leases", data=claim, headers={"content-type": "application/json"}))
                if r.status == 204:
                    return
                with lock:
                    claimed[0] += 1
            except urllib.error.URLError:
                with lock:
                    errors[0] += 1

    threads = [threading.Thread(target=worker, args=(n,)) for n in range(WORKERS)]
    t0 = time.time()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    dt = time.time() - t0
    print(f"{label:<38} {WORKERS} concurrent fake workers: {claimed[0]} claims in {dt:.2f} s = "
          f"{claimed[0] / dt:.0f} claims/s, {errors[0]} errors", flush=True)


def main():
    d = tempfile.mkdtemp()
    servers = []
    pg, stop = cluster()
    try:
        srv, url = start_server(os.path.join(d, "c.db"))
        servers.append(srv)
        run("SQLite, one server", [url])
        srv.terminate(); srv.wait()
        db = fresh_database(pg, "oga_claims_one")
        srv, url = start_server(db)
        servers.append(srv)
        run("PostgreSQL, one server", [url])
        srv.terminate(); srv.wait()
        db = fresh_database(pg, "oga_claims_two")
        a, url_a = start_server(db)
        b, url_b = start_server(db)
        servers += [a, b]
        run("PostgreSQL, two servers on one database", [url_a, url_b])
    finally:
        for s in servers:
            if s.poll() is None:
                s.terminate(); s.wait()
        if stop:
            subprocess.run(stop, shell=True)


main()
