"""One job through the real server on loopback: 1 worker of one thread against 2 (the long-parts
issue's "2 one-thread workers ≥ 1.8× one"), side by side in one run.

For each worker count, starts a server with that many local workers of one thread, submits the
job, polls it every second until it ends, and prints the wall time and the time in each phase
(prepare: the calibrate tasks and the prepare task and pre-passes; search; verify), REF, OGA and
the improvement. Then the ratio of the wall times and of the phases, and whether the two
schedules are bit-identical (they must be: every task is a pure function of the job).
Each run also prints the time its tasks spent leased, summed by kind (what one worker would have
to do alone, if a worker ran as fast beside another as alone: with two of them on two cores each
runs slower, so the sum overstates a one-worker run's wall), and each phase's ETA against the real
remaining time (bench/loopback.py: eta_table, phase_eta_table).
Usage: python3 bench/served.py PART
  PART: waveN (`wave --passes N`, calibrated K*, case kf), or the path of a G-code program
        (bench/loopback.py, job_spec; FIRST=n keeps its first n lines, CASE=both the case).
  WORKERS="1 2" (the default) the worker counts to run, in order; with one count no ratio.
  POLLS=FILE writes every poll (seconds since submission, phase, steps done, steps total, eta_s)
  of each run there as JSON, by worker count."""
import json, os, sqlite3, subprocess, sys, tempfile, urllib.request
import loopback

part = sys.argv[1]
root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
W = os.path.join(root, "target/release/oga-worker")
S = os.path.join(root, "target/release/oga-server")
subprocess.run(["cargo", "build", "--release", "-q", "--bins"], cwd=root, check=True)
spec = loopback.job_spec(W, part)


def served(workers, d):
    log = open(os.path.join(d, f"w{workers}.log"), "w")
    srv, url = loopback.start_server(S, "--db", os.path.join(d, f"w{workers}.db"), "--local-workers",
                                     str(workers), "--worker-threads", "1", "--lease-secs", "60",
                                     stderr=log)
    try:
        v, polls = loopback.run_job(url, spec)
        assert v["status"] == "done", v
        job = v["id"]
        report = json.load(urllib.request.urlopen(url + "/v1/jobs/" + job + "/report"))
        schedule = urllib.request.urlopen(urllib.request.Request(
            url + "/v1/jobs/" + job + "/schedule", headers={"accept": "text/csv"})).read()
    finally:
        srv.terminate()
        srv.wait()
        log.close()
    # The workers' line for the pre-pass and the verify phase's tasks: what each spent after
    # computing (its delivery, the server's check included), which their ETA must foresee.
    ends = [l.split("oga-worker: ")[1].strip() for l in open(os.path.join(d, f"w{workers}.log"))
            if "oga-worker: task" in l and any(k in l for k in ("(prepass)", "(verify)", "(robustness)"))]
    print(f"{workers} worker(s): " + "; ".join(ends))
    # Each descent's responses, simulated or kept from the same worker's earlier descents.
    for l in open(os.path.join(d, f"w{workers}.log")):
        if "oga-worker: calibrate task" in l:
            print("  " + l.split("oga-worker: ")[1].strip())
    busy = {}
    with sqlite3.connect(os.path.join(d, f"w{workers}.db")) as db:
        for kind, ms in db.execute("SELECT kind, SUM(finished_ms - started_ms) FROM tasks "
                                   "WHERE job_id = ? AND state = 'done' GROUP BY kind", (job,)):
            busy[kind] = ms / 1000.0
    wall = polls[-1][0]
    entered = loopback.phase_entries(polls)
    verify = entered.get("verify", wall)
    marks = [min(entered.get("search", verify), verify), verify]  # a short search may go unseen
    phases = {"prepare": marks[0], "search": marks[1] - marks[0], "verify": wall - marks[1]}
    return wall, phases, report, schedule, polls, busy


counts = [int(n) for n in os.environ.get("WORKERS", "1 2").split()]
with tempfile.TemporaryDirectory() as d:
    runs = {n: served(n, d) for n in counts}
if os.environ.get("POLLS"):
    with open(os.environ["POLLS"], "w") as f:
        json.dump({n: run[4] for n, run in runs.items()}, f)
r = runs[counts[-1]][2]
print(f"{part}: {r['trajectory']['samples']} samples, case {spec['search']['case']}, "
      f"{r['segments']['count']} segments; phases known to ±1 s (the poll period)")
for n, (wall, phases, r, _, _, busy) in runs.items():
    print(f"{n} worker(s) of one thread: wall {wall:.0f} s = prepare {phases['prepare']:.0f} + search "
          f"{phases['search']:.0f} + verify {phases['verify']:.0f} s; REF {r['ref']['mean_abs_um']:.4f} µm, "
          f"OGA {r['oga']['mean_abs_um']:.4f} µm, {r['oga']['improvement_pct']:.2f} %")
    print(f"  tasks leased, summed: {sum(busy.values()):.0f} s (" +
          ", ".join(f"{k} {v:.0f}" for k, v in sorted(busy.items())) + ")")
if 1 in runs and 2 in runs:
    (w1, p1, _, s1, *_), (w2, p2, _, s2, *_) = runs[1], runs[2]
    print(f"2 workers against 1: wall {w1 / w2:.2f}×; prepare {p1['prepare'] / max(p2['prepare'], 1e-9):.2f}×, "
          f"search {p1['search'] / max(p2['search'], 1e-9):.2f}×, verify {p1['verify'] / max(p2['verify'], 1e-9):.2f}×")
    print("schedules bit-identical:", s1 == s2)
print(f"against the planned path {r['dense']['improvement_pct']:.2f} %; {r['oga']['violations']} violations")
h = r.get("held_out")
if h:
    print(f"held out on {len(h['cases'])} models: worst {h['worst_pct']:.2f} % ({h['worst_variant']}), "
          f"median {h['median_pct']:.2f} %; independent simulator {h['cases'][0]['improvement_pct']:.2f} %")
    print("\n".join(loopback.held_out_lines(h)))
p = r["restart"].get("prepass")
if p:
    print(f"pre-pass: first run as searched from each start {p['first_run_um']} µm, held on the whole part "
          f"{p.get('held_um', [])} µm, chosen start {p['chosen']}")
for n, (*_, polls, _) in runs.items():
    print(f"the ETA with {n} worker(s) of one thread:")
    print("\n".join(loopback.eta_table(polls)))
    for phase in ("prepare", "verify"):
        print("\n".join(loopback.phase_eta_table(polls, phase)))
