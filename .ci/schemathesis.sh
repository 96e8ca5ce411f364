#!/usr/bin/env bash
# Property-based API tests with schemathesis against the server's own OpenAPI document, on
# loopback: once with tokens (every request carries the client token; the worker endpoints
# must then answer 403 as documented) and once without tokens (loopback only, everything open).
# Every check runs (`--checks all`); the run fails on any finding.
# Usage: .ci/schemathesis.sh [examples per operation]   (default 100; 14 operations)
set -euo pipefail
cd "$(dirname "$0")/.."
examples=${1:-100}
if ! command -v st >/dev/null 2>&1; then
  python3 -m pip install -q 'schemathesis>=4,<5'
fi
server=target/release/oga-server
[ -x "$server" ] || cargo build --release --bins >/dev/null
tmp=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$tmp"' EXIT

run() {
  local name=$1; shift
  "$server" serve --bind 127.0.0.1:0 --db "$tmp/$name.db" --lease-secs 5 "$@" > "$tmp/$name.out" 2> "$tmp/$name.err" &
  local pid=$!
  local url=""
  for _ in $(seq 1 100); do
    url=$(sed -n 's/^listening on //p' "$tmp/$name.out")
    [ -n "$url" ] && break
    sleep 0.1
  done
  [ -n "$url" ] || { echo "the server did not start" >&2; cat "$tmp/$name.err" >&2; exit 1; }
  echo "== schemathesis ($name): $url, $examples examples per operation"
  local auth=()
  if [ "$name" = tokens ]; then auth=(-H "Authorization: Bearer client-secret"); fi
  st --config-file .ci/schemathesis.toml run "$url/v1/openapi.json" --checks all \
     --max-examples "$examples" --seed 1 --suppress-health-check all --request-timeout 20 \
     --no-color "${auth[@]}"
  kill "$pid"; wait "$pid" 2>/dev/null || true
}

run tokens --client-token client-secret --worker-token worker-secret
run open
