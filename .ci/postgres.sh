#!/usr/bin/env bash
# Starts a throw-away PostgreSQL cluster for the tests and benchmarks: Debian's `postgresql`
# package (installed if missing), `initdb` in a fresh temporary directory as an unprivileged
# user, `pg_ctl` on a free loopback port. Prints two lines: the cluster's URL (for
# OGA_TEST_POSTGRES or `oga-server serve --db`) and the command that stops it and deletes it.
#   eval "$(bash .ci/postgres.sh | sed -n '1s/^/export OGA_TEST_POSTGRES=/p; 2s/^/PG_STOP=/p')"
set -euo pipefail

bindir() { ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1; }
if [ -z "$(bindir)" ]; then
  echo "installing Debian's postgresql package" >&2
  export DEBIAN_FRONTEND=noninteractive
  (apt-get update -qq && apt-get install -y -qq --no-install-recommends postgresql) >&2
fi
bin=$(bindir)
[ -x "$bin/initdb" ] || { echo "no PostgreSQL server binaries under /usr/lib/postgresql" >&2; exit 1; }

# initdb refuses to run as root: as root, run the cluster as an unprivileged user.
run_as=()
if [ "$(id -u)" = 0 ]; then
  id oga-pg >/dev/null 2>&1 || useradd --system --no-create-home --shell /usr/sbin/nologin oga-pg
  run_as=(setpriv --reuid=oga-pg --regid="$(id -g oga-pg)" --init-groups --)
fi

dir=$(mktemp -d /tmp/oga-pg.XXXXXX)
chmod 755 "$dir"
[ "$(id -u)" = 0 ] && chown oga-pg "$dir"
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
"${run_as[@]}" "$bin/initdb" -D "$dir/data" -U oga --auth=trust -E UTF8 --no-locale >"$dir/initdb.log" 2>&1 \
  || { cat "$dir/initdb.log" >&2; exit 1; }
"${run_as[@]}" "$bin/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 \
  -o "-p $port -k $dir -c listen_addresses=127.0.0.1 -c max_connections=300" start >/dev/null \
  || { cat "$dir/server.log" >&2; exit 1; }
echo "postgres://oga@127.0.0.1:$port/postgres"
echo "${run_as[*]} $bin/pg_ctl -D $dir/data -m immediate stop >/dev/null; rm -rf $dir"
