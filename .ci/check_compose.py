"""Checks that docker-compose.yml parses and agrees with the CLI (no Docker engine in CI)."""
import re
import sys

text = open("docker-compose.yml").read()
try:
    import yaml  # PyYAML, when available
    doc = yaml.safe_load(text)
    services = doc["services"]
    assert set(services) == {"server", "worker", "postgres", "server-2"}, services.keys()
    assert services["worker"]["deploy"]["replicas"] >= 1
    for name in ["postgres", "server-2"]:
        assert services[name]["profiles"] == ["postgres"], name
    assert services["server-2"]["command"][:2] == services["server"]["command"][:2]
    assert services["server-2"]["environment"] == services["server"]["environment"]
    server_cmd, worker_cmd = services["server"]["command"], services["worker"]["command"]
except ImportError:
    server_cmd = re.search(r'oga-server", "serve".*', text).group(0)
    worker_cmd = re.search(r'oga-worker", "join".*', text).group(0)
flags = " ".join(server_cmd) if isinstance(server_cmd, list) else server_cmd
for flag in ["--bind", "--db"]:
    assert flag in flags, flag
wflags = " ".join(worker_cmd) if isinstance(worker_cmd, list) else worker_cmd
assert "--server" in wflags
for var in ["OGA_CLIENT_TOKEN", "OGA_WORKER_TOKEN", "OGA_DB", "OGA_DB_POOL", "OGA_SERVERS"]:
    assert var in text, var
print("docker-compose.yml: ok")
