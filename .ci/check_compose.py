"""Checks that docker-compose.yml parses and agrees with the CLI (no Docker engine in CI)."""
import re
import sys

text = open("docker-compose.yml").read()
try:
    import yaml  # PyYAML, when available
    doc = yaml.safe_load(text)
    services = doc["services"]
    assert set(services) == {"server", "worker"}, services.keys()
    assert services["worker"]["deploy"]["replicas"] >= 1
    server_cmd, worker_cmd = services["server"]["command"], services["worker"]["command"]
except ImportError:
    server_cmd = re.search(r'oga-server", "serve".*', text).group(0)
    worker_cmd = re.search(r'oga-worker", "join".*', text).group(0)
flags = " ".join(server_cmd) if isinstance(server_cmd, list) else server_cmd
for flag in ["--bind", "--db"]:
    assert flag in flags, flag
wflags = " ".join(worker_cmd) if isinstance(worker_cmd, list) else worker_cmd
assert "--server" in wflags
for var in ["OGA_CLIENT_TOKEN", "OGA_WORKER_TOKEN"]:
    assert var in text, var
print("docker-compose.yml: ok")
