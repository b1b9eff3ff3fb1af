#!/usr/bin/env bash
# Generated clients end to end: a Python client (openapi-python-client, PyPI, pinned here) and a TypeScript
# client (openapi-typescript + openapi-fetch, pinned in package.json; run `npm ci` first) are generated from
# openapi/openapi.yaml into target/clients/, and each runs the whole flow (flow.py, flow.ts) against its own
# `recmv serve` on 127.0.0.1 with a temp data dir: upload, job, poll, download, cancel, delete.
# Usage: scripts/clients/run.sh [path/to/recmv]   (default target/debug/recmv)
set -euo pipefail
cd "$(dirname "$0")/../.."

BIN=$(realpath "${1:-target/debug/recmv}")
OUT=target/clients
VENV=$OUT/venv
HERE=scripts/clients
if [ ! -x "$VENV/bin/openapi-python-client" ]; then
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install --quiet openapi-python-client==0.29.1 python-dateutil==2.9.0.post0
fi

WORK=$(mktemp -d)
SERVER_PID=
stop_server() {
    if [ -n "$SERVER_PID" ]; then kill "$SERVER_PID" 2>/dev/null || true; wait "$SERVER_PID" 2>/dev/null || true; fi
    SERVER_PID=
}
trap 'stop_server; rm -rf "$WORK"' EXIT

# Starts a server on a fresh data dir named $1 and sets BASE to its URL.
start_server() {
    local data="$WORK/$1" log="$WORK/$1.log"
    mkdir -p "$data"
    # Made before the server starts: the loop below may read the log before the shell opens it.
    : > "$log.stdout"
    "$BIN" serve --bind 127.0.0.1:0 --data-dir "$data" --database-url "sqlite://$data/recmv.db" \
        --workers 1 > "$log.stdout" 2> "$log.stderr" &
    SERVER_PID=$!
    BASE=
    for _ in $(seq 1 100); do
        BASE=$(sed -n 's/^recmv listening on //p' "$log.stdout")
        [ -n "$BASE" ] && return 0
        sleep 0.1
    done
    echo "server did not start:"; cat "$log.stderr"; exit 1
}

# A small synthetic capture, zipped with its files at the archive's root.
"$BIN" synth --out "$WORK/capture" --frames 6 --size 128 > /dev/null
python3 -c 'import shutil, sys; shutil.make_archive(sys.argv[1], "zip", root_dir=sys.argv[2])' \
    "$WORK/capture" "$WORK/capture"
ARCHIVE=$WORK/capture.zip

rm -rf "$OUT/python" "$OUT/ts"
mkdir -p "$OUT/python" "$OUT/ts"
"$VENV/bin/openapi-python-client" generate --path openapi/openapi.yaml --config "$HERE/python-client.yaml" \
    --meta none --output-path "$OUT/python/recmv_client" > "$OUT/python/generate.log" 2>&1 \
    || { cat "$OUT/python/generate.log"; exit 1; }
node "$HERE/gen-ts.mjs" openapi/openapi.yaml "$OUT/ts/schema.ts"
cp "$HERE/flow.ts" "$OUT/ts/"
# Type-checked against the generated types: a spec change that breaks the flow fails here.
npx --no-install tsc --strict --target es2022 --module nodenext --moduleResolution nodenext --types node \
    --outDir "$OUT/ts" "$OUT/ts/flow.ts"

# Both flows run even when the first fails, so one run says what each client meets.
FAILED=0
start_server python
PYTHONPATH="$OUT/python" "$VENV/bin/python" "$HERE/flow.py" "$BASE" "$ARCHIVE" || FAILED=1
stop_server

start_server ts
node "$OUT/ts/flow.js" "$BASE" "$ARCHIVE" || FAILED=1
stop_server
exit "$FAILED"
