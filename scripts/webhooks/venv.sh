#!/usr/bin/env bash
# The webhook tests' receiver runs in its own venv with the Standard Webhooks reference library from PyPI,
# pinned here, the way scripts/schemathesis.sh pins its tools. Prints the venv's python.
# Usage: scripts/webhooks/venv.sh   (the tests call it; it installs once, into target/webhooks-venv)
set -euo pipefail
cd "$(dirname "$0")/../.."

VENV=target/webhooks-venv
if [ ! -x "$VENV/bin/python" ] || ! "$VENV/bin/python" -c 'import standardwebhooks' 2>/dev/null; then
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install --quiet standardwebhooks==1.1.0
fi
echo "$(pwd)/$VENV/bin/python"
