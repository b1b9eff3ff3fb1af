#!/usr/bin/env bash
# Property-based API testing: schemathesis (PyPI, pinned) drives a running `recmv serve` from
# openapi/openapi.yaml and fails on any 5xx or any response that breaks the spec.
# Usage: scripts/schemathesis.sh [path/to/recmv]   (default target/debug/recmv)
set -euo pipefail
cd "$(dirname "$0")/.."

BIN=$(realpath "${1:-target/debug/recmv}")
VENV=target/schemathesis-venv
if [ ! -x "$VENV/bin/st" ]; then
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install --quiet schemathesis==4.32.5
fi

WORK=$(mktemp -d)
SERVER_PID=
cleanup() {
    if [ -n "$SERVER_PID" ]; then kill "$SERVER_PID" 2>/dev/null || true; wait "$SERVER_PID" 2>/dev/null || true; fi
    rm -rf "$WORK"
}
trap cleanup EXIT

# With keys, so the auth checks (missing and bad keys) are exercised too.
echo "st-key schemathesis" > "$WORK/keys"
# Made before the server starts: the loop below may read the log before the shell opens it.
: > "$WORK/stdout"
"$BIN" serve --bind 127.0.0.1:0 --data-dir "$WORK/var" --database-url "sqlite://$WORK/var/recmv.db" \
    --api-keys "$WORK/keys" --max-upload-bytes 1000000 > "$WORK/stdout" 2> "$WORK/stderr" &
SERVER_PID=$!
BASE=
for _ in $(seq 1 100); do
    BASE=$(sed -n 's/^recmv listening on //p' "$WORK/stdout")
    [ -n "$BASE" ] && break
    sleep 0.1
done
if [ -z "$BASE" ]; then echo "server did not start:"; cat "$WORK/stderr"; exit 1; fi

# One worker: with two threads, hypothesis can build ASTs concurrently, and CPython 3.11 then fails
# at random with "AST constructor recursion depth mismatch" (a race in the interpreter, not the API).
# Run from the temp folder: schemathesis keeps a cache in its working directory, which stays out of the repo.
ROOT=$(pwd)
cd "$WORK"
"$ROOT/$VENV/bin/st" --config-file "$ROOT/scripts/schemathesis.toml" run "$ROOT/openapi/openapi.yaml" --url "$BASE" \
    --header "Authorization: Bearer st-key" \
    --checks all \
    --max-examples "${ST_MAX_EXAMPLES:-40}" \
    --workers 1 \
    --seed 1 \
    --no-color
