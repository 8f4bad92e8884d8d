#!/usr/bin/env bash
# A throwaway PostgreSQL server for the benchmark server's tests (Debian's
# postgresql package, installed by scripts/install-deps.sh test):
#   url=$(scripts/postgres.sh start DIR)   # a new cluster in DIR (empty or missing),
#                                          # on 127.0.0.1 at a free port; prints its URL
#   scripts/postgres.sh stop DIR           # stops it and removes DIR
# The cluster trusts connections from this machine (user postgres, no password) and
# listens on loopback only; as root it runs as the postgres user (PostgreSQL refuses
# to run as root).
set -euo pipefail
what=${1:?start or stop}
dir=${2:?the cluster folder}

bin=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1)
[ -x "$bin/pg_ctl" ] || { echo "postgres.sh: no PostgreSQL server (apt-get install postgresql)" >&2; exit 1; }
as_owner() {
    if [ "$(id -u)" = 0 ]; then
        # From /: the postgres user may not be allowed into the caller's folder.
        (cd / && runuser -u postgres -- "$@")
    else
        "$@"
    fi
}

case "$what" in
    start)
        mkdir -p "$dir"
        [ "$(id -u)" = 0 ] && chown postgres: "$dir"
        as_owner "$bin/initdb" -D "$dir/data" -U postgres -A trust -E UTF8 --no-sync >"$dir/initdb.log" 2>&1 ||
            { cat "$dir/initdb.log" >&2; exit 1; }
        port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
        as_owner "$bin/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 \
            -o "-c listen_addresses=127.0.0.1 -p $port -k $dir -c fsync=off -c max_connections=200" start >/dev/null ||
            { cat "$dir/server.log" >&2; exit 1; }
        echo "postgres://postgres@127.0.0.1:$port"
        ;;
    stop)
        if [ -f "$dir/data/postmaster.pid" ]; then
            as_owner "$bin/pg_ctl" -D "$dir/data" -m fast -w stop >/dev/null || true
        fi
        rm -rf "$dir"
        ;;
    *)
        echo "postgres.sh: start or stop, not $what" >&2
        exit 1
        ;;
esac
