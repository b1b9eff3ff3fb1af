#!/usr/bin/env bash
# Bundles the three.js modules the dashboard's viewer imports (scripts/dashboard/three-entry.js) into
# templates/dashboard/vendor/three.min.js with esbuild, both pinned in package.json, and copies three's
# licence beside it. `--check` rebuilds into a temp folder and fails when the committed files differ.
set -euo pipefail
cd "$(dirname "$0")/../.."
out=templates/dashboard/vendor
if [[ "${1:-}" == "--check" ]]; then
  out=$(mktemp -d)
  trap 'rm -rf "$out"' EXIT
fi
[[ -x node_modules/.bin/esbuild && -d node_modules/three ]] || npm ci --no-audit --no-fund
version=$(node -p "require('./node_modules/three/package.json').version")
node_modules/.bin/esbuild scripts/dashboard/three-entry.js --bundle --minify --format=esm \
  --target=es2020 --legal-comments=none --log-level=warning \
  --banner:js="/* three.js ${version} (MIT, see LICENSE beside this file): a subset bundled by scripts/dashboard/vendor.sh */" \
  --outfile="$out/three.min.js"
cp node_modules/three/LICENSE "$out/LICENSE"
if [[ "${1:-}" == "--check" ]]; then
  for f in three.min.js LICENSE; do
    cmp -s "$out/$f" "templates/dashboard/vendor/$f" || {
      echo "templates/dashboard/vendor/$f is not what scripts/dashboard/vendor.sh builds; run it and commit" >&2
      exit 1
    }
  done
  echo "dashboard vendor files match their build"
fi
