"""Two schedules of one part compared segment by segment against the planned path (the
robust-schedules issue: where does one search lose against another?). Each schedule is replayed
with `oga-worker simulate --schedule --trace` on the job with objective `path`, and so is its
K* held (the same rows with K*'s gains), so every figure is against the path whatever objective
the schedule was searched with. Give two runs of `bench/long-part.sh` with SCHEDULE=, REPORT= and
JOB= set (A first; the schedules as .json), on the same part and segment plan:

  SCHEDULE=a.json REPORT=a-report.json JOB=a-job.json bash bench/long-part.sh impeller.ngc
  OBJECTIVE=chords SCHEDULE=b.json REPORT=b-report.json bash bench/long-part.sh impeller.ngc
  python3 bench/segments.py a-job.json a-report.json a.json b-report.json b.json

Prints the whole part's REF and OGA of each, then one row per segment, the segments where A
loses most first: mean |ε_C| over its cutting samples, µm, A's excess over B in mm·samples, the
boundary, and whether each whole piece kept K* held (the safeguard)."""
import copy, csv, json, os, subprocess, sys, tempfile

W = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "target/release/oga-worker")
job, report_a, schedule_a, report_b, schedule_b = sys.argv[1:6]
spec = json.load(open(job))
spec["search"]["objective"] = "path"
reports = json.load(open(report_a)), json.load(open(report_b))


def replay(tmp, k_star, schedule, held):
    """|ε_C| per sample against the path (µm) and the cutting flags of `schedule` replayed with
    `k_star` as the job's K*; with `held`, K* on every row instead."""
    s = copy.deepcopy(spec)
    s["reference_gains"] = k_star
    doc = json.load(open(schedule))
    if held:
        for row in doc["rows"]:
            row["gains"] = [[k_star[a]["kp"], k_star[a]["kf"]] for a in doc["axes"]]
    job_file, schedule_file, trace = (os.path.join(tmp, n) for n in ("job.json", "schedule.json", "trace.csv"))
    json.dump(s, open(job_file, "w"))
    json.dump(doc, open(schedule_file, "w"))
    subprocess.run([W, "simulate", job_file, "--schedule", schedule_file, "--trace", trace, "--json"],
                   check=True, stdout=subprocess.DEVNULL)
    with open(trace) as f:
        rows = csv.reader(f)
        header = next(rows)
        e, c = header.index("eps_c_mm"), header.index("cutting")
        out = [(abs(float(r[e])) * 1000.0, r[c] == "1") for r in rows]
    return [v for v, _ in out], [k for _, k in out]


runs = []
with tempfile.TemporaryDirectory() as tmp:
    for report, schedule in ((reports[0], schedule_a), (reports[1], schedule_b)):
        k_star = report["reference_gains"]
        ref, flags = replay(tmp, k_star, schedule, True)
        oga, _ = replay(tmp, k_star, schedule, False)
        runs.append((ref, oga))
cutting = flags  # the same job, so the same cutting samples in every replay


def cutting_in(a, b):
    """The cutting samples of `a … b`."""
    return [k for k in range(a, b) if cutting[k]]


def mean(values, ks):
    return sum(values[k] for k in ks) / max(len(ks), 1)


def kept(segment):
    return {True: "K* held", False: "search", None: "–"}[(segment.get("safeguard") or {}).get("fell_back")]


whole = cutting_in(0, len(cutting))
for name, report, (ref, oga) in zip("AB", reports, runs):
    r, o = mean(ref, whole), mean(oga, whole)
    print(f"{name} ({report['search']['objective']}): K* {json.dumps(report['reference_gains'])}; "
          f"against the path REF {r:.4f} → OGA {o:.4f} µm, {100 * (1 - o / r):.2f} %")
segments = [s["per_segment"] for s in (reports[0]["segments"], reports[1]["segments"])]
if [(s["start"], s["end"]) for s in segments[0]] != [(s["start"], s["end"]) for s in segments[1]]:
    sys.exit("the two runs cut the part into other segments")
rows = []
for sa, sb in zip(*segments):
    a, b = sa["start"], sa["end"]
    ks = cutting_in(a, b)
    ref_a, oga_a, ref_b, oga_b = (mean(v, ks) for v in (*runs[0], *runs[1]))
    m = len(ks)
    rows.append(((oga_a - oga_b) * m / 1000.0, sa["index"], a, b, m, ref_a, oga_a, ref_b, oga_b, sa["boundary"], kept(sa), kept(sb)))
worse = [r for r in rows if r[0] > 0]
print(f"A worse than B in {len(worse)} of {len(rows)} segments by {sum(r[0] for r in worse):.3f} mm·samples, "
      f"better in {sum(1 for r in rows if r[0] < 0)} by {-sum(r[0] for r in rows if r[0] < 0):.3f}")
print("| segment | samples | cutting | REF A | OGA A | REF B | OGA B | A − B, mm·samples | boundary | kept, A / B |")
print("|---|---|---|---|---|---|---|---|---|---|")
for r in sorted(rows, reverse=True):
    print(f"| {r[1]} | {r[2]}…{r[3]} | {r[4]} | {r[5]:.4f} | {r[6]:.4f} | {r[7]:.4f} | {r[8]:.4f} | {r[0]:+.3f} | {r[9]} | {r[10]} / {r[11]} |")
