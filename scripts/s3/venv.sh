#!/usr/bin/env bash
# The S3 tests' server: moto's server mode from PyPI, pinned here, in its own venv (as scripts/webhooks/venv.sh
# does for the webhook receiver). Prints the venv's moto_server. The tests call it; it installs once, into
# target/s3-venv.
set -euo pipefail
cd "$(dirname "$0")/../.."

VENV=target/s3-venv
# A lock: the store tests and the whole-system test may ask at once.
mkdir -p target
exec 9> target/s3-venv.lock
flock 9
if [ ! -x "$VENV/bin/moto_server" ] || ! "$VENV/bin/python" -c 'import moto.server' 2>/dev/null; then
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install --quiet 'moto[server]==5.2.5'
fi
echo "$(pwd)/$VENV/bin/moto_server"
