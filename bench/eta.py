"""Each phase's ETA against the real remaining time (the long-parts issue, item 3).

Runs one job through the real server on loopback with local workers of one thread each, polls
the job every second, and when the search phase has ended compares every ETA the server gave
(`eta_s`: the larger of the steps left at the job's rate since its first segment started and
the longest unfinished segment at one task's rate, `server::progress`) with the time the search
really still took from that poll on. Prints, at progress of 10, 25, 50, 75 and 90 % of the
steps, the ETA, the real remaining time and the ETA's error, and the median and the largest
|error| over every poll with at least 30 s left. Then the same for the prepare and the verify
phases, whose ETA is the longest remaining time their tasks' workers report (worker::eta), at 10,
25, 50, 75 and 90 % of the phase's time (a prepare phase has one only in its pre-pass stage).
Usage: python3 bench/eta.py PART [workers]
  PART: waveN (`wave --passes N`, calibrated K*, case kf), or the path of a G-code program
        (LinuxCNC's impeller, say: ball end r 3 mm, kf, five tuned axes, horizon 75, as
        bench/long-part.sh; FIRST=n keeps its first n lines); workers: default 2."""
import os, subprocess, sys, tempfile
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
        v, polls = loopback.run_job(url, spec)
        assert v["status"] == "done", v
    finally:
        srv.terminate()
        srv.wait()

print(f"{part}, {workers} workers of one thread:")
print("\n".join(loopback.eta_table(polls)))
for phase in ("prepare", "verify"):
    print("\n".join(loopback.phase_eta_table(polls, phase)))
