#!/usr/bin/env bash
# The dashboard in a real browser: Debian's chromium (installed here when missing; never a browser
# download) driven by playwright-core (pinned in package.json) through scripts/dashboard/browser.mjs,
# against `recmv serve` on 127.0.0.1 with a temp data dir: once without API keys, once with a key file.
# Writes target/dashboard-viewer.png (and -keys.png), the viewer as the test saw it, and the whole job
# page and the upload form beside it (-page.png, -upload.png).
# Usage: scripts/dashboard/run.sh [path/to/recmv]   (default target/debug/recmv)
set -euo pipefail
cd "$(dirname "$0")/../.."

BIN=$(realpath "${1:-target/debug/recmv}")
if ! command -v chromium > /dev/null; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium > /dev/null
fi
[ -d node_modules/playwright-core ] || npm ci --no-audit --no-fund
export CHROMIUM=${CHROMIUM:-$(command -v chromium)}

WORK=$(mktemp -d)
. scripts/lib/server.sh
trap 'stop_server; rm -rf "$WORK"' EXIT

# A small synthetic capture (8 frames of 128 px), zipped with its files at the archive's root.
"$BIN" synth --out "$WORK/capture" --frames 8 --size 128 > /dev/null 2>&1
python3 -c 'import shutil, sys; shutil.make_archive(sys.argv[1], "zip", root_dir=sys.argv[2])' \
    "$WORK/capture" "$WORK/capture"
mkdir -p target

# The SSE reader alone, with a fake fetch: chunking, comments, resumption with Last-Event-ID.
node --test scripts/dashboard/sse.test.mjs

start=$(date +%s)
start_server open --total-threads 2
node scripts/dashboard/browser.mjs "$BASE" "$WORK/capture.zip" target/dashboard-viewer.png ""
stop_server

KEY=dash-$(head -c 12 /dev/urandom | od -An -tx1 | tr -d ' \n')
echo "$KEY dashboard-tenant" > "$WORK/api-keys"
start_server keys --total-threads 2 --api-keys "$WORK/api-keys"
node scripts/dashboard/browser.mjs "$BASE" "$WORK/capture.zip" target/dashboard-viewer-keys.png "$KEY"
stop_server
echo "dashboard browser test: both passes took $(( $(date +%s) - start )) s"
echo "dashboard: 2 passed, 0 failed"
