#!/usr/bin/env bash
# A throwaway PostgreSQL server for the tests and the ingest benchmark:
# Debian's postgresql (installed here with apt-get when missing), a new
# cluster in DIR owned by the `postgres` user (initdb refuses root), on a
# free loopback port with trust auth for the role `aros`.
#
#   eval "$(bash scripts/postgres.sh start DIR)"   # exports AROS_TEST_POSTGRES
#   bash scripts/postgres.sh stop DIR
#   bash scripts/postgres.sh resume DIR   # start a stopped cluster again, same port
#
# AROS_TEST_POSTGRES is the server's maintenance URL
# (postgres://aros@127.0.0.1:PORT/postgres); each test creates its own
# database on it.
set -euo pipefail
cmd=${1:?start or stop}
dir=${2:?a directory for the cluster}
bin=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -1 || true)
if [ -z "$bin" ] || [ ! -x "$bin/initdb" ]; then
  echo "== installing postgresql for the tests" >&2
  apt-get update -qq >&2 && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >&2
  bin=$(ls -d /usr/lib/postgresql/*/bin | sort -V | tail -1)
fi
as_pg() {
  if [ "$(id -u)" = 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi
}
case "$cmd" in
start)
  mkdir -p "$dir"
  [ "$(id -u)" = 0 ] && chown postgres "$dir"
  port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
  as_pg "$bin/initdb" -D "$dir/data" -U aros --auth=trust -E UTF8 --locale=C.UTF-8 > "$dir/initdb.log" 2>&1 \
    || { cat "$dir/initdb.log" >&2; exit 1; }
  # Tests and replicas open many pools: room for 600 connections.
  as_pg "$bin/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 \
    -o "-p $port -k $dir -c listen_addresses=127.0.0.1 -c max_connections=600 -c shared_buffers=128MB" start > /dev/null \
    || { cat "$dir/server.log" >&2; exit 1; }
  echo "$port" > "$dir/port"
  echo "export AROS_TEST_POSTGRES=postgres://aros@127.0.0.1:$port/postgres"
  ;;
resume)
  port=$(cat "$dir/port")
  as_pg "$bin/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 \
    -o "-p $port -k $dir -c listen_addresses=127.0.0.1 -c max_connections=600 -c shared_buffers=128MB" start > /dev/null \
    || { cat "$dir/server.log" >&2; exit 1; }
  ;;
stop)
  as_pg "$bin/pg_ctl" -D "$dir/data" -m fast -w stop > /dev/null 2>&1 || true
  ;;
*) echo "usage: $0 start|stop|resume DIR" >&2; exit 2 ;;
esac
