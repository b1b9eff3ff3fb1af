#!/usr/bin/env bash
# End-to-end check of compose.yaml: starts the stack (PostgreSQL, the S3 server, one API, two workers), uploads
# a synthetic capture through the API with a key, runs JOBS preview jobs, follows each job's SSE stream to its
# terminal event, downloads result.glb, and checks that both workers ran jobs and that the bucket holds the
# objects; then takes the stack down with its volumes. Extra compose files (say, local stand-ins for images
# that cannot be pulled) go in COMPOSE_FILE as compose reads it: COMPOSE_FILE=compose.yaml:override.yaml.
# Needs: docker with compose (v2 plugin or docker-compose 1.29+), curl, python3. Usage: scripts/compose-check.sh
set -euo pipefail
cd "$(dirname "$0")/.."

JOBS=${JOBS:-4}
PROJECT=${PROJECT:-recmv-check}
BASE=http://127.0.0.1:8080
if docker compose version > /dev/null 2>&1; then COMPOSE=(docker compose); else COMPOSE=(docker-compose); fi
COMPOSE+=(-p "$PROJECT")
WORK=$(mktemp -d)

# compose.yaml reads ./api-keys; a key of our own if there is none, removed after.
MADE_KEYS=0
if [ ! -f api-keys ]; then
    echo "check-$(python3 -c 'import secrets; print(secrets.token_hex(16))') compose-check" > api-keys
    chmod 644 api-keys
    MADE_KEYS=1
fi
KEY=$(awk 'NF >= 2 && $1 !~ /^#/ {print $1; exit}' api-keys)
cleanup() {
    local rc=$?
    # On failure the services' last words are what tells why.
    [ "$rc" = 0 ] || "${COMPOSE[@]}" logs --no-color --tail 40 || true
    "${COMPOSE[@]}" down -v > /dev/null 2>&1 || true
    [ "$MADE_KEYS" = 0 ] || rm -f api-keys
    rm -rf "$WORK"
}
trap cleanup EXIT

"${COMPOSE[@]}" up -d --build
for _ in $(seq 1 120); do curl -sf "$BASE/readyz" > /dev/null && break; sleep 1; done
curl -sf "$BASE/readyz" > /dev/null || { echo "the API never became ready"; "${COMPOSE[@]}" logs api; exit 1; }
echo "API ready; services: $("${COMPOSE[@]}" ps --services | tr '\n' ' ')"

# A small synthetic capture made by the image itself, zipped without its ground truth.
docker run --rm --user "$(id -u)" -v "$WORK:/out" --entrypoint recmv recmv \
    synth --out /out/synth --frames 12 --size 64 --garments long_sleeve_upper,long_pants > /dev/null 2>&1
python3 scripts/lib/zip-capture.py "$WORK/synth" "$WORK/capture.zip"

AUTH=(-H "authorization: Bearer $KEY")
code=$(curl -s -o /dev/null -w '%{http_code}' "$BASE/v1/jobs")
[ "$code" = 401 ] || { echo "without a key the API answered $code, not 401"; exit 1; }
CAP=$(curl -sf "${AUTH[@]}" -X POST -H 'content-type: application/zip' --data-binary @"$WORK/capture.zip" \
    "$BASE/v1/captures" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
echo "capture $CAP uploaded"
JOB_IDS=()
for _ in $(seq 1 "$JOBS"); do
    JOB_IDS+=("$(curl -sf "${AUTH[@]}" -X POST -H 'content-type: application/json' \
        -d "{\"capture_id\":\"$CAP\",\"preset\":\"preview\",\"threads\":1}" "$BASE/v1/jobs" |
        python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')")
done
for job in "${JOB_IDS[@]}"; do
    curl -sN --max-time 900 "${AUTH[@]}" "$BASE/v1/jobs/$job/events" > "$WORK/$job.sse"
    grep -q '^event: terminal' "$WORK/$job.sse" || { echo "job $job: no terminal event"; exit 1; }
    status=$(curl -sf "${AUTH[@]}" "$BASE/v1/jobs/$job" | python3 -c 'import json,sys; print(json.load(sys.stdin)["status"])')
    [ "$status" = succeeded ] || { echo "job $job ended $status"; cat "$WORK/$job.sse"; exit 1; }
    curl -sf "${AUTH[@]}" -o "$WORK/$job.glb" "$BASE/v1/jobs/$job/result.glb"
    echo "job $job: succeeded, $(grep -c '^id:' "$WORK/$job.sse") events, result.glb $(wc -c < "$WORK/$job.glb") bytes"
done

# Every result is a glTF binary with one mesh per garment; the workers are told apart by their lease names.
python3 - "$WORK" "${JOB_IDS[@]}" <<'PY'
import json, struct, sys
work, jobs = sys.argv[1], sys.argv[2:]
workers = set()
for job in jobs:
    data = open(f"{work}/{job}.glb", "rb").read()
    magic, version, length = struct.unpack_from("<4sII", data)
    assert magic == b"glTF" and version == 2 and length == len(data), f"{job}: not a glTF 2 binary"
    chunk_len, chunk_type = struct.unpack_from("<I4s", data, 12)
    gltf = json.loads(data[20:20 + chunk_len])
    names = sorted(m.get("name", "") for m in gltf["meshes"])
    assert len(names) == 2, f"{job}: meshes {names}"
    for block in open(f"{work}/{job}.sse").read().split("\n\n"):
        for line in block.splitlines():
            if line.startswith("data:"):
                event = json.loads(line[5:])
                worker = (event.get("data") or {}).get("worker") if isinstance(event, dict) else None
                if worker:
                    workers.add(worker)
print(f"results: {len(jobs)} glTF binaries with meshes {names}; workers that ran jobs: {len(workers)}")
assert len(workers) == 2, f"expected both workers to run jobs, saw {sorted(workers)}"
PY

# The objects are in the bucket, not on a container's disk: listed from the bucket service's image, with
# boto3 where it has python (the moto stand-in), else with MinIO's mc.
LIST_PY="import boto3
s3 = boto3.client('s3', endpoint_url='http://minio:9000', aws_access_key_id='recmv',
                  aws_secret_access_key='recmv-secret', region_name='us-east-1')
for page in s3.get_paginator('list_objects_v2').paginate(Bucket='recmv'):
    for o in page.get('Contents', []):
        print(o['Key'])"
LIST_MC="mc alias set s3 http://minio:9000 recmv recmv-secret > /dev/null && mc ls --recursive s3/recmv | awk '{print \$NF}'"
"${COMPOSE[@]}" run --rm --no-deps --entrypoint python3 bucket -c "$LIST_PY" > "$WORK/bucket.txt" 2> /dev/null ||
    "${COMPOSE[@]}" run --rm --no-deps --entrypoint /bin/sh bucket -c "$LIST_MC" > "$WORK/bucket.txt"
CAPTURES=$(grep -c 'captures/' "$WORK/bucket.txt" || true)
RESULTS=$(grep -c 'result\.glb$' "$WORK/bucket.txt" || true)
echo "bucket recmv: $(wc -l < "$WORK/bucket.txt") objects, $CAPTURES under captures/, $RESULTS result.glb"
[ "$CAPTURES" -ge 1 ] && [ "$RESULTS" -ge "$JOBS" ] || { echo "the bucket lacks the capture or the results"; exit 1; }
echo "PASSED compose check"
