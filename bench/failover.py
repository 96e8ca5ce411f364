"""Two servers on one PostgreSQL database, one of them killed (-9) during a 10-job run: every job
must end done with each task accepted exactly once, and no worker may idle longer than one lease.
Two one-thread workers, each joined to both servers (`--server a,b` and `--server b,a`); the
jobs are `wave --passes 1`, case kf, the paper's gains as reference, submitted to server a,
which is killed once the first job is done.
Prints the jobs done, the completions, the leases that expired, and each worker's longest wait
between the end of one lease and its next claim (from the lease ledger), against the lease.
Usage: python3 bench/failover.py [postgres-cluster-url]  (without one, .ci/postgres.sh starts one)"""
import json, os, subprocess, sys, tempfile, time, urllib.request

root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
rel = lambda name: os.path.join(root, "target/release", name)
LEASE_S, JOBS = 4.0, 10


def psql(url, sql):
    out = subprocess.run(["psql", "-At", "-F", "\t", url, "-c", sql], check=True,
                         capture_output=True, text=True).stdout
    return [line.split("\t") for line in out.splitlines() if line]


def main():
    if len(sys.argv) > 1:
        pg, stop = sys.argv[1], None
    else:
        out = subprocess.run(["bash", os.path.join(root, ".ci/postgres.sh")], check=True,
                             capture_output=True, text=True).stdout.splitlines()
        pg, stop = out[0], out[1]
    subprocess.run(["psql", "-q", pg, "-c", "DROP DATABASE IF EXISTS oga_failover WITH (FORCE)",
                    "-c", "CREATE DATABASE oga_failover"], check=True, capture_output=True)
    db = pg.rsplit("/", 1)[0] + "/oga_failover"
    d = tempfile.mkdtemp()
    procs = []
    env = {k: v for k, v in os.environ.items() if k not in ("OGA_DB", "OGA_WORKER_TOKEN")}
    try:
        urls = []
        for _ in range(2):
            srv = subprocess.Popen([rel("oga-server"), "serve", "--bind", "127.0.0.1:0", "--db", db,
                                    "--lease-secs", str(LEASE_S)], stdout=subprocess.PIPE,
                                   stderr=open(os.path.join(d, f"server{len(urls)}.log"), "w"),
                                   text=True, env=env)
            procs.append(srv)
            urls.append(srv.stdout.readline().split()[-1])
        spec = json.loads(subprocess.run([rel("oga-worker"), "example", "wave"], check=True,
                                         capture_output=True, text=True).stdout)
        spec["search"]["case"] = "kf"
        spec["search"]["segment_steps"] = 150
        spec["reference_gains"] = {"y": {"kp": 1.2, "kf": 0.9}, "z": {"kp": 1.8, "kf": 0.8},
                                   "a": {"kp": 1.0, "kf": 0.9}}
        ids = []
        for i in range(JOBS):
            spec["name"] = f"failover {i}"
            req = urllib.request.Request(urls[0] + "/v1/jobs", data=json.dumps(spec).encode(),
                                         headers={"content-type": "application/json"})
            ids.append(json.load(urllib.request.urlopen(req))["id"])
        for n, order in enumerate([urls, urls[::-1]]):
            procs.append(subprocess.Popen(
                [rel("oga-worker"), "join", "--server", ",".join(order), "--name", f"w{n}",
                 "--threads", "1", "--spool", os.path.join(d, f"spool{n}")],
                stdout=subprocess.DEVNULL, stderr=open(os.path.join(d, f"w{n}.log"), "w"), env=env))
        status = lambda url, i: json.load(urllib.request.urlopen(f"{url}/v1/jobs/{i}"))["status"]
        t0 = time.time()
        while not any(status(urls[1], i) == "done" for i in ids):
            assert time.time() - t0 < 300, "no job finished"
            time.sleep(0.2)
        procs[0].kill()
        procs[0].wait()
        killed = time.time() - t0
        while not all(status(urls[1], i) in ("done", "failed", "cancelled") for i in ids):
            assert time.time() - t0 < 900, "the run did not finish"
            time.sleep(0.5)
        wall = time.time() - t0
        done = sum(status(urls[1], i) == "done" for i in ids)
        counts = psql(db, "SELECT COUNT(*), SUM(CASE WHEN completions = 1 THEN 1 ELSE 0 END) "
                          "FROM tasks WHERE state = 'done'")[0]
        expired = psql(db, "SELECT COUNT(*) FROM leases WHERE state = 'expired'")[0][0]
        leases = psql(db, "SELECT worker_id, claimed_ms, COALESCE(ended_ms, 0) FROM leases "
                          "ORDER BY worker_id, claimed_ms")
        gaps = {}
        for (w, c, e), nxt in zip(leases, leases[1:]):
            if nxt[0] == w and int(e) > 0:
                gaps[w] = max(gaps.get(w, 0), int(nxt[1]) - int(e))
        print(f"two servers on one PostgreSQL database, {JOBS} jobs, 2 one-thread workers, "
              f"server a killed -9 at {killed:.1f} s: {done}/{JOBS} jobs done in {wall:.1f} s; "
              f"{counts[1]}/{counts[0]} done tasks accepted exactly once; {expired} leases expired; "
              "longest wait between a lease's end and the next claim: "
              + ", ".join(f"{w} {g / 1000:.2f} s" for w, g in sorted(gaps.items()))
              + f" (lease {LEASE_S:.0f} s)", flush=True)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
        if stop:
            subprocess.run(stop, shell=True)


main()
