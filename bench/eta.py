"""The search phase's ETA against the real remaining time (the long-parts issue, item 3).

Runs one job through the real server on loopback with local workers of one thread each, polls
the job every second, and when the search phase has ended compares every ETA the server gave
(`eta_s`: the larger of the steps left at the job's rate since its first segment started and
the longest unfinished segment at one task's rate, `server::progress`) with the time the search
really still took from that poll on. Prints, at progress of 10, 25, 50, 75 and 90 % of the
steps, the ETA, the real remaining time and the ETA's error, and the median and the largest
|error| over every poll with at least 30 s left.
Usage: python3 bench/eta.py PART [workers]
  PART: waveN (`wave --passes N`, calibrated K*, case kf), or the path of a G-code program
        (LinuxCNC's impeller, say: ball end r 3 mm, kf, five tuned axes, horizon 75, as
        bench/long-part.sh; FIRST=n keeps its first n lines); workers: default 2."""
import json, os, subprocess, sys, tempfile, time, urllib.request
import loopback

part = sys.argv[1]
workers = int(sys.argv[2]) if len(sys.argv) > 2 else 2
root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
W = os.path.join(root, "target/release/oga-worker")
S = os.path.join(root, "target/release/oga-server")
subprocess.run(["cargo", "build", "--release", "-q", "--bins"], cwd=root, check=True)

spec = loopback.job_spec(W, part)

with tempfile.TemporaryDirectory() as d:
    srv, url = loopback.start_server(S, "--db", os.path.join(d, "eta.db"), "--local-workers",
                                     str(workers), "--worker-threads", "1")
    try:
        t0 = time.time()
        req = urllib.request.Request(url + "/v1/jobs", data=json.dumps(spec).encode(),
                                     headers={"content-type": "application/json"})
        job = json.load(urllib.request.urlopen(req))
        polls, search_end = [], None
        for _ in range(4 * 3600):  # at most four hours of polls, one a second
            v = json.load(urllib.request.urlopen(url + "/v1/jobs/" + job["id"]))
            now = time.time() - t0
            if v["phase"] == "search":
                polls.append((now, v["progress"]["steps_done"], v["progress"]["steps_total"], v["eta_s"]))
            elif polls and search_end is None:
                search_end = now
            if v["status"] in ("done", "failed", "cancelled"):
                break
            time.sleep(1.0)
        assert v["status"] == "done", v
        if search_end is None:
            search_end = time.time() - t0
    finally:
        srv.terminate()
        srv.wait()

estimated = [(t, done / total, eta, search_end - t) for t, done, total, eta in polls if eta is not None and total]
assert estimated, "the search ended before the server could estimate it"
print(f"{part}, {workers} workers of one thread: search phase {polls[0][0]:.0f} … {search_end:.0f} s "
      f"after submission ({search_end - polls[0][0]:.0f} s), {len(estimated)} polls with an ETA; "
      f"search end known to ±1 s (the poll period)")
print("| progress | ETA s | real remaining s | ETA error |")
print("|---|---|---|---|")
for q in (0.10, 0.25, 0.50, 0.75, 0.90):
    t, share, eta, real = min(estimated, key=lambda e: abs(e[1] - q))
    print(f"| {100 * share:.0f} % | {eta:.0f} | {real:.0f} | {100 * (eta - real) / real:+.0f} % |")
errors = sorted(abs(eta - real) / real for _, _, eta, real in estimated if real >= 30)
if errors:
    print(f"over {len(errors)} polls with at least 30 s left: median |error| {100 * errors[len(errors) // 2]:.0f} %, "
          f"largest {100 * errors[-1]:.0f} %")
