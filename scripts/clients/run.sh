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
. scripts/lib/server.sh
trap 'stop_server; rm -rf "$WORK"' EXIT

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
start_server python --database-url "sqlite://$WORK/python/recmv.db"
PYTHONPATH="$OUT/python" "$VENV/bin/python" "$HERE/flow.py" "$BASE" "$ARCHIVE" || FAILED=1
stop_server

start_server ts --database-url "sqlite://$WORK/ts/recmv.db"
node "$OUT/ts/flow.js" "$BASE" "$ARCHIVE" || FAILED=1
stop_server
exit "$FAILED"
