"""The real server on loopback, for the benchmark scripts (`import loopback` from bench/)."""
import json, os, subprocess, time, urllib.request


def start_server(server_bin, *args, stderr=subprocess.DEVNULL):
    """`oga-server serve` on 127.0.0.1, port 0, with `args` (OGA_DB left out of its environment):
    the process and its URL, once /healthz answers (at most 10 s). `stderr`: where its standard
    error (and its local workers') goes."""
    srv = subprocess.Popen([server_bin, "serve", "--bind", "127.0.0.1:0", *args],
                           stdout=subprocess.PIPE, stderr=stderr, text=True,
                           env={k: v for k, v in os.environ.items() if k != "OGA_DB"})
    url = srv.stdout.readline().split()[-1]
    for _ in range(100):
        try:
            urllib.request.urlopen(url + "/healthz")
            break
        except Exception:
            time.sleep(0.1)
    return srv, url


def job_spec(worker_bin, part):
    """The job spec of a benchmark PART: `waveN` (`wave --passes N`, calibrated K*, case kf), or
    the path of a G-code program (LinuxCNC's impeller, say: ball end r 3 mm, case kf, five tuned
    axes, horizon 75, as bench/long-part.sh; FIRST=n keeps its first n lines, CASE=kp|kf|both
    sets the case, kf unless given). Either part: MEMBERS=kf,kf_chords names the portfolio's
    searches, with PRESET=extended (the program's preset is paper unless given)."""
    if part.startswith("wave"):
        spec = json.loads(subprocess.check_output([worker_bin, "example", "wave", "--passes", part[4:]]))
        spec["search"]["case"] = "kf"
        return with_portfolio(spec)
    text = open(part).read()
    if os.environ.get("FIRST"):
        text = "\n".join(text.splitlines()[: int(os.environ["FIRST"])]) + "\n"
    spec = json.loads(subprocess.check_output([worker_bin, "example", "wave", "--passes", "1"]))
    spec["tool"] = {"torus_radius_mm": 0.0, "tube_radius_mm": 3.0}
    spec["search"].update({"case": os.environ.get("CASE", "kf"), "preset": "paper", "axes": ["x", "y", "z", "a", "c"], "horizon": 75})
    spec["trajectory"] = {"program": {"format": "gcode", "text": text}}
    return with_portfolio(spec)


def with_portfolio(spec):
    """`spec` with the PRESET and MEMBERS of the environment, where given."""
    if os.environ.get("PRESET"):
        spec["search"]["preset"] = os.environ["PRESET"]
    if os.environ.get("MEMBERS"):
        spec["search"]["members"] = os.environ["MEMBERS"].split(",")
    return spec


def run_job(url, spec):
    """Submits `spec` to the server at `url` and polls it every second until it ends (at most four
    hours of polls). Returns the final job view and the polls: (seconds since submission, phase,
    steps done, steps total, eta_s) each."""
    t0 = time.time()
    req = urllib.request.Request(url + "/v1/jobs", data=json.dumps(spec).encode(),
                                 headers={"content-type": "application/json"})
    job = json.load(urllib.request.urlopen(req))
    polls = []
    for _ in range(4 * 3600):
        v = json.load(urllib.request.urlopen(url + "/v1/jobs/" + job["id"]))
        p = v.get("progress") or {}
        polls.append((time.time() - t0, v["phase"], p.get("steps_done"), p.get("steps_total"), v.get("eta_s")))
        if v["status"] in ("done", "failed", "cancelled"):
            break
        time.sleep(1.0)
    return v, polls


def phase_entries(polls):
    """Seconds since submission at which each phase was first seen (known to ±1 s, the poll period)."""
    entered = {}
    for t, phase, *_ in polls:
        entered.setdefault(phase, t)
    return entered


def eta_table(polls):
    """The search ETA against the real remaining time: at 10, 25, 50, 75 and 90 % of the steps,
    then the median and largest |error| over the polls with at least 30 s left. Lines of text."""
    search = [(t, done, total, eta) for t, phase, done, total, eta in polls if phase == "search"]
    if not search:
        return ["no poll saw the search phase"]
    after = [t for t, phase, *_ in polls if t > search[-1][0]]
    search_end = after[0] if after else search[-1][0]
    estimated = [(t, done / total, eta, search_end - t) for t, done, total, eta in search
                 if eta is not None and total]
    if not estimated:
        return ["the search ended before the server could estimate it"]
    lines = [f"search phase {search[0][0]:.0f} … {search_end:.0f} s after submission "
             f"({search_end - search[0][0]:.0f} s), {len(estimated)} polls with an ETA; "
             f"search end known to ±1 s (the poll period)",
             "| progress | ETA s | real remaining s | ETA error |", "|---|---|---|---|"]
    for q in (0.10, 0.25, 0.50, 0.75, 0.90):
        t, share, eta, real = min(estimated, key=lambda e: abs(e[1] - q))
        error = f"{100 * (eta - real) / real:+.0f} %" if real > 0 else "–"
        lines.append(f"| {100 * share:.0f} % | {eta:.0f} | {real:.0f} | {error} |")
    errors = sorted(abs(eta - real) / real for _, _, eta, real in estimated if real >= 30)
    if errors:
        lines.append(f"over {len(errors)} polls with at least 30 s left: median |error| "
                     f"{100 * errors[len(errors) // 2]:.0f} %, largest {100 * errors[-1]:.0f} %")
    return lines


def phase_eta_table(polls, phase):
    """The ETA of the prepare or verify phase (the longest remaining time its tasks' workers
    reported, server::progress::phase_eta_s) against the real remaining time: at 10, 25, 50, 75
    and 90 % of the phase's time, then how many polls had an ETA and the median and largest
    |error| over those with at least 5 s left. Lines of text."""
    inside = [(t, eta) for t, seen, _, _, eta in polls if seen == phase]
    if not inside:
        return [f"no poll saw the {phase} phase"]
    after = [t for t, *_ in polls if t > inside[-1][0]]
    start, end = inside[0][0], (after[0] if after else inside[-1][0])
    estimated = [(t, eta, end - t) for t, eta in inside if eta is not None]
    lines = [f"{phase} phase {start:.0f} … {end:.0f} s after submission ({end - start:.0f} s), "
             f"{len(estimated)} of {len(inside)} polls with an ETA; its end known to ±1 s"]
    if not estimated:
        return lines
    lines += ["| time into the phase | ETA s | real remaining s | ETA error |", "|---|---|---|---|"]
    for q in (0.10, 0.25, 0.50, 0.75, 0.90):
        target = start + q * (end - start)
        t, eta, real = min(estimated, key=lambda e: abs(e[0] - target))
        if abs(t - target) > max(1.5, 0.05 * (end - start)):
            lines.append(f"| {100 * q:.0f} % | no ETA then | {end - target:.0f} | – |")
            continue
        error = f"{eta - real:+.0f} s ({100 * (eta - real) / real:+.0f} %)" if real > 0 else f"{eta - real:+.0f} s"
        lines.append(f"| {100 * (t - start) / max(end - start, 1e-9):.0f} % | {eta:.0f} | {real:.0f} | {error} |")
    errors = sorted(abs(eta - real) / real for _, eta, real in estimated if real >= 5)
    if errors:
        lines.append(f"over {len(errors)} polls with at least 5 s left: median |error| "
                     f"{100 * errors[len(errors) // 2]:.0f} %, largest {100 * errors[-1]:.0f} %")
    return lines


def held_out_lines(h):
    """The lines a benchmark prints under a report's held-out summary `h`: each model whose floor
    (every motor on its setpoint, engine::heldout::floor_um) takes 1 % of REF off, with what
    perfect tracking would show there, and the share of what each model allows."""
    lines = []
    for c in h["cases"]:
        if c.get("floor_um") is not None and c["floor_um"] > 0.01 * c["ref_mean_abs_um"]:
            ceiling = 100.0 * (1.0 - c["floor_um"] / c["ref_mean_abs_um"])
            lines.append(f"  {c['variant']}: floor {c['floor_um']:.4f} µm (every motor on its setpoint), "
                         f"perfect tracking {ceiling:.2f} %, OGA {c['improvement_pct']:.2f} %")
    p = h.get("worst_share_of_possible")
    if p:
        lines.append(f"  share of what each model allows: {100 * p['share']:.1f} % (lowest: {p['variant']})")
    return lines
