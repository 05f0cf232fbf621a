#!/usr/bin/env bash
# Starts the local Redis (6379) and PostgreSQL (5432) that the tests use, when one is not
# answering. This machine kind starts both before a session; CI or a restarted machine may not.
set -uo pipefail

redis_up() {
  (exec 3<>/dev/tcp/127.0.0.1/6379 && printf 'PING\r\n' >&3 && IFS= read -r -t 2 line <&3 && [[ $line == +PONG* ]]) 2>/dev/null
}
pg_up() {
  if command -v pg_isready >/dev/null; then pg_isready -q -h 127.0.0.1 -p 5432; else (exec 3<>/dev/tcp/127.0.0.1/5432) 2>/dev/null; fi
}
wait_for() {  # name, check function
  for _ in $(seq 1 60); do "$2" && return 0; sleep 0.5; done
  echo "services.sh: $1 did not come up" >&2
  return 1
}

if ! redis_up; then
  echo "services.sh: starting Redis on 127.0.0.1:6379"
  command -v redis-server >/dev/null || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq redis-server; }
  redis-server --daemonize yes --bind 127.0.0.1 --port 6379 --save "" --appendonly no --dir /tmp \
    --logfile /tmp/hbim-redis.log
  wait_for Redis redis_up || exit 1
fi

if ! pg_up; then
  echo "services.sh: starting PostgreSQL on 127.0.0.1:5432"
  if ls /etc/postgresql >/dev/null 2>&1 && command -v pg_ctlcluster >/dev/null; then
    for v in $(ls /etc/postgresql); do pg_ctlcluster --skip-systemctl-redirect "$v" main start || true; done
  else
    echo "services.sh: no PostgreSQL cluster is installed here" >&2
    exit 1
  fi
  wait_for PostgreSQL pg_up || exit 1
fi
