#!/usr/bin/env bash
# A PostgreSQL server on 127.0.0.1 for the harness's tests (and for trying `--storage` by hand):
# installs Debian's postgresql when it is missing, starts a private cluster as the postgres user, and
# prints its URL. Idempotent: a running server is reused. Run as root. The cluster trusts every
# connection, which is why it listens on the loopback address only.
set -euo pipefail
PORT=${RIG_PG_PORT:-54329}
DATA=${RIG_PG_DATA:-/var/tmp/rig-postgres}

exec 9>"$DATA.lock"  # two test runs starting it at once
flock 9
if ! compgen -G '/usr/lib/postgresql/*/bin/pg_ctl' >/dev/null; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >/dev/null
fi
BIN=$(ls -d /usr/lib/postgresql/*/bin | sort -V | tail -n 1)
if ! "$BIN/pg_isready" -q -h 127.0.0.1 -p "$PORT"; then
    if [ ! -f "$DATA/PG_VERSION" ]; then
        install -d -o postgres -g postgres -m 700 "$DATA"
        runuser -u postgres -- "$BIN/initdb" -D "$DATA" -U postgres -A trust >/dev/null
    fi
    runuser -u postgres -- "$BIN/pg_ctl" -D "$DATA" -l "$DATA/server.log" -w \
        -o "-c listen_addresses=127.0.0.1 -p $PORT -k $DATA" start >/dev/null 9>&-  # the server must not hold the lock
fi
echo "postgresql://postgres@127.0.0.1:$PORT/postgres"
