"""The real server on loopback, for the benchmark scripts (`import loopback` from bench/)."""
import os, subprocess, time, urllib.request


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
