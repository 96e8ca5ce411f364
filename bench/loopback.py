"""The real server on loopback, for the benchmark scripts (`import loopback` from bench/)."""
import json, os, subprocess, time, urllib.request


def start_server(server_bin, *args):
    """`oga-server serve` on 127.0.0.1, port 0, with `args` (OGA_DB left out of its environment):
    the process and its URL, once /healthz answers (at most 10 s)."""
    srv = subprocess.Popen([server_bin, "serve", "--bind", "127.0.0.1:0", *args],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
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
    axes, horizon 75, as bench/long-part.sh; FIRST=n keeps its first n lines)."""
    if part.startswith("wave"):
        spec = json.loads(subprocess.check_output([worker_bin, "example", "wave", "--passes", part[4:]]))
        spec["search"]["case"] = "kf"
        return spec
    text = open(part).read()
    if os.environ.get("FIRST"):
        text = "\n".join(text.splitlines()[: int(os.environ["FIRST"])]) + "\n"
    spec = json.loads(subprocess.check_output([worker_bin, "example", "wave", "--passes", "1"]))
    spec["tool"] = {"torus_radius_mm": 0.0, "tube_radius_mm": 3.0}
    spec["search"].update({"case": "kf", "preset": "paper", "axes": ["x", "y", "z", "a", "c"], "horizon": 75})
    spec["trajectory"] = {"program": {"format": "gcode", "text": text}}
    return spec
