# Sourced by the scripts that test against a live `recmv serve` (BIN and WORK set by the caller).
# start_server NAME [SERVE ARGS...] starts one on 127.0.0.1:0 with a fresh data dir $WORK/NAME and sets
# BASE to its URL and SERVER_PID; stop_server ends it. The caller's EXIT trap should call stop_server.

SERVER_PID=
stop_server() {
    if [ -n "$SERVER_PID" ]; then kill "$SERVER_PID" 2>/dev/null || true; wait "$SERVER_PID" 2>/dev/null || true; fi
    SERVER_PID=
}

start_server() {
    local name=$1 data="$WORK/$1" log="$WORK/$1.log"
    shift
    mkdir -p "$data"
    # Made before the server starts: the loop below may read the log before the shell opens it.
    : > "$log.stdout"
    "$BIN" serve --bind 127.0.0.1:0 --data-dir "$data" --workers 1 "$@" > "$log.stdout" 2> "$log.stderr" &
    SERVER_PID=$!
    BASE=
    for _ in $(seq 1 100); do
        BASE=$(sed -n 's/^recmv listening on //p' "$log.stdout")
        [ -n "$BASE" ] && return 0
        sleep 0.1
    done
    echo "server $name did not start:"; cat "$log.stderr"; exit 1
}
