#!/usr/bin/env bash
# A throwaway PostgreSQL server on loopback for the tuning tests.
#
#   eval "$(.ci/postgres.sh start)"   # exports PERDPP_TEST_POSTGRES_URL and PERDPP_TEST_POSTGRES_DATA
#   .ci/postgres.sh stop "$PERDPP_TEST_POSTGRES_DATA"
#
# `start` installs Debian's postgresql package when no server binaries are found,
# initialises a cluster in a fresh temporary folder, starts it on 127.0.0.1 at a
# free port, creates the database `perdpp_test` and prints two `export` lines.
# The server refuses to run as root, so as root every server command runs as the
# `postgres` user that the Debian package creates.
set -euo pipefail

pg_bin() {
    # Newest installed major version; Debian keeps the binaries off PATH.
    local dir
    dir=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1 || true)
    if [[ -n "$dir" && -x "$dir/initdb" ]]; then
        echo "$dir"
    fi
}

as_owner() {
    if [[ "$(id -u)" == 0 ]]; then
        runuser -u postgres -- "$@"
    else
        "$@"
    fi
}

free_port() {
    python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

start() {
    local bin
    bin=$(pg_bin)
    if [[ -z "$bin" ]]; then
        echo "postgres.sh: installing postgresql from Debian's packages" >&2
        export DEBIAN_FRONTEND=noninteractive
        apt-get update -qq >&2
        apt-get install -y -qq postgresql >&2
        bin=$(pg_bin)
        [[ -n "$bin" ]] || { echo "postgres.sh: no initdb after installing postgresql" >&2; exit 1; }
    fi
    local data port
    data=$(mktemp -d /tmp/perdpp-pg.XXXXXX)
    if [[ "$(id -u)" == 0 ]]; then
        chown postgres: "$data"
    fi
    # Trust auth is fine: the server listens on loopback only and lives for one CI run.
    as_owner "$bin/initdb" -D "$data/db" -A trust -U postgres -E UTF8 >"$data/initdb.log" 2>&1 \
        || { cat "$data/initdb.log" >&2; exit 1; }
    port=$(free_port)
    as_owner "$bin/pg_ctl" -D "$data/db" -l "$data/server.log" -w -t 60 \
        -o "-c listen_addresses=127.0.0.1 -p $port -k $data -c max_connections=50" start >&2 \
        || { cat "$data/server.log" >&2; exit 1; }
    as_owner "$bin/createdb" -h 127.0.0.1 -p "$port" -U postgres perdpp_test >&2
    echo "export PERDPP_TEST_POSTGRES_URL=postgresql://postgres@127.0.0.1:$port/perdpp_test"
    echo "export PERDPP_TEST_POSTGRES_DATA=$data"
}

stop() {
    local data=${1:?usage: postgres.sh stop DATA_DIR}
    local bin
    bin=$(pg_bin)
    if [[ -n "$bin" && -d "$data/db" ]]; then
        as_owner "$bin/pg_ctl" -D "$data/db" -m fast -w stop >&2 || true
    fi
    rm -rf "$data"
}

case "${1:-}" in
    start) start ;;
    stop) shift; stop "$@" ;;
    *) echo "usage: $0 start | stop DATA_DIR" >&2; exit 2 ;;
esac
