#!/usr/bin/env bash
# Load test on this machine: with one job running on a 1-thread budget, wrk hammers GET /v1/jobs/{id}
# while 100 SSE subscribers follow the job's events; then every subscriber's stream is checked against
# the full event log. Targets: >= 2000 requests/s, p99 < 50 ms, all 100 subscribers get every event.
# STORES picks the stores, measured one after the other in one sitting: `sqlite` is one `recmv serve`
# (role all) on SQLite; `postgres` is an API process (`--role api`) and a worker process (`--role worker`)
# on PostgreSQL (a schema of its own in $PG_URL, dropped after), wrk and the subscribers on the API process
# and the job on the worker, its events reaching the API by LISTEN/NOTIFY.
# Needs: wrk (apt-get install -y wrk), curl, python3, psql for postgres. Loopback only; bounded in time.
# Usage: scripts/load-test.sh   (env: STORES="sqlite postgres" PG_URL=postgres://postgres@127.0.0.1:5432/test
#        PRESET=standard FRAMES=300 DURATION=20s CONNECTIONS=32 SUBSCRIBERS=100 BIN=target/release/recmv)
set -euo pipefail
cd "$(dirname "$0")/.."

STORES=${STORES:-sqlite postgres}
PG_URL=${PG_URL:-postgres://postgres@127.0.0.1:5432/test}
# A `standard` job on 300 frames lasts about 5 minutes at 1 thread under the load (release binary): long
# enough to outlast wrk, short enough for every subscriber's stream to reach the terminal event.
PRESET=${PRESET:-standard}
FRAMES=${FRAMES:-300}
DURATION=${DURATION:-20s}
CONNECTIONS=${CONNECTIONS:-32}
SUBSCRIBERS=${SUBSCRIBERS:-100}
command -v wrk > /dev/null || { echo "wrk is missing: apt-get install -y wrk"; exit 1; }

# BIN=path measures that binary instead of building the release one.
if [ -z "${BIN:-}" ]; then
    nice cargo build --release --bin recmv
    BIN=target/release/recmv
fi
WORK=$(mktemp -d)
SERVER_PIDS=()
SUB_PIDS=()
SCHEMAS=()
stop_servers() {
    for p in "${SUB_PIDS[@]}"; do kill "$p" 2>/dev/null || true; done
    SUB_PIDS=()
    for p in "${SERVER_PIDS[@]}"; do kill "$p" 2>/dev/null || true; wait "$p" 2>/dev/null || true; done
    SERVER_PIDS=()
}
cleanup() {
    stop_servers
    for s in "${SCHEMAS[@]}"; do psql -q "$PG_URL" -c "DROP SCHEMA IF EXISTS $s CASCADE" || true; done
    rm -rf "$WORK"
}
trap cleanup EXIT

# A synthetic capture of FRAMES frames of 64x64 (the truth in gt/ left out): one the upload's capture check
# accepts, as a hand-drawn patch of clothes no longer is.
"$BIN" synth --out "$WORK/synth" --frames "$FRAMES" --size 64 --garments long_sleeve_upper,long_pants > /dev/null
python3 scripts/lib/zip-capture.py "$WORK/synth" "$WORK/capture.zip"

# Starts `recmv serve ARGS...` with its output in $WORK/NAME.*; sets STARTED to the address it listens on.
# Not in a $(...) subshell, so that SERVER_PIDS keeps the process for the cleanup.
start_server() {
    local name=$1
    shift
    RUST_LOG=warn "$BIN" serve --bind 127.0.0.1:0 --max-concurrent-requests 4096 "$@" \
        > "$WORK/$name.stdout" 2> "$WORK/$name.stderr" &
    SERVER_PIDS+=($!)
    local base=
    for _ in $(seq 1 100); do
        base=$(sed -n 's/^recmv listening on //p' "$WORK/$name.stdout")
        [ -n "$base" ] && break
        sleep 0.1
    done
    [ -n "$base" ] || { echo "$name did not start" >&2; cat "$WORK/$name.stderr" >&2; exit 1; }
    STARTED=$base
}

# One store's run: prints its RESULT line and answers whether it met the targets.
run_store() {
    local store=$1 run="$WORK/$1"
    mkdir -p "$run"
    # One job at a time on one thread: the job's budget is what the issue measures against.
    if [ "$store" = sqlite ]; then
        start_server sqlite --data-dir "$run/var" --database-url "sqlite://$run/var/recmv.db" \
            --workers 1 --total-threads 1
    else
        local schema="loadtest_$$_$RANDOM"
        psql -q "$PG_URL" -c "CREATE SCHEMA $schema"
        SCHEMAS+=("$schema")
        local sep='?'
        case "$PG_URL" in *\?*) sep='&' ;; esac
        local db="$PG_URL${sep}options=-c%20search_path%3D$schema"
        # Both processes keep their objects in one folder (the object store), their scratch files apart.
        local objects="file://$run/objects"
        mkdir -p "$run/objects"
        start_server worker --role worker --data-dir "$run/worker" --database-url "$db" --object-store "$objects" \
            --workers 1 --total-threads 1
        start_server api --role api --data-dir "$run/api" --database-url "$db" --object-store "$objects" \
            --total-threads 1
    fi
    BASE=$STARTED

    CAP=$(curl -sf -X POST -H 'content-type: application/zip' --data-binary @"$WORK/capture.zip" "$BASE/v1/captures" |
        python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
    JOB=$(curl -sf -X POST -H 'content-type: application/json' \
        -d "{\"capture_id\":\"$CAP\",\"preset\":\"$PRESET\",\"threads\":1}" "$BASE/v1/jobs" |
        python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
    status() { curl -sf "$BASE/v1/jobs/$JOB" | python3 -c 'import json,sys; print(json.load(sys.stdin)["status"])'; }
    for _ in $(seq 1 100); do [ "$(status)" = running ] && break; sleep 0.1; done
    echo "$store: capture $CAP ($FRAMES frames of 64x64), job $JOB: $(status)"

    for i in $(seq 1 "$SUBSCRIBERS"); do
        curl -sN --max-time 600 "$BASE/v1/jobs/$JOB/events" > "$run/sse-$i.txt" &
        SUB_PIDS+=($!)
    done
    sleep 1

    wrk -t2 -c"$CONNECTIONS" -d"$DURATION" --latency "$BASE/v1/jobs/$JOB" | tee "$run/wrk.txt"
    AFTER=$(status)
    echo "$store: job status when wrk ended: $AFTER"

    for _ in $(seq 1 3000); do [ "$(status)" = succeeded ] && break; sleep 0.2; done
    for p in "${SUB_PIDS[@]}"; do wait "$p" || true; done
    SUB_PIDS=()
    curl -sN --max-time 30 "$BASE/v1/jobs/$JOB/events" > "$run/sse-all.txt"
    TOTAL=$(grep -c '^id:' "$run/sse-all.txt")
    COMPLETE=0
    for i in $(seq 1 "$SUBSCRIBERS"); do
        if cmp -s <(grep '^id:' "$run/sse-$i.txt") <(grep '^id:' "$run/sse-all.txt") &&
            grep -q '^event: terminal' "$run/sse-$i.txt"; then
            COMPLETE=$((COMPLETE + 1))
        fi
    done
    stop_servers

    RPS=$(awk '/^Requests\/sec/ {print $2}' "$run/wrk.txt")
    P99=$(awk '$1 == "99%" {print $2}' "$run/wrk.txt")
    P99_MS=$(python3 -c "import sys; v=sys.argv[1]; print(float(v[:-2]) if v.endswith('ms') else float(v[:-2])/1000 if v.endswith('us') else float(v[:-1])*1000)" "$P99")
    NON2XX=$(awk '/Non-2xx/ {print $NF}' "$run/wrk.txt")
    RESULTS+=("RESULT store=$store requests/s=$RPS p99=${P99_MS}ms non2xx=${NON2XX:-0} job_during_load=$AFTER events=$TOTAL subscribers_complete=$COMPLETE/$SUBSCRIBERS")
    python3 -c "import sys; sys.exit(0 if float('$RPS') >= 2000 and $P99_MS < 50 and $COMPLETE == $SUBSCRIBERS and '${NON2XX:-0}' == '0' and '$AFTER' == 'running' else 1)"
}

RESULTS=()
FAILED=0
for store in $STORES; do
    run_store "$store" || FAILED=1
done
printf '%s\n' "${RESULTS[@]}"
[ "$FAILED" = 0 ] || { echo "FAILED the targets"; exit 1; }
echo "PASSED the targets"
