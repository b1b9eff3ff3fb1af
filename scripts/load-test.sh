#!/usr/bin/env bash
# Load test on this machine: with one job running on a 1-thread budget, wrk hammers GET /v1/jobs/{id}
# while 100 SSE subscribers follow the job's events; then every subscriber's stream is checked against
# the full event log. Targets: >= 2000 requests/s, p99 < 50 ms, all 100 subscribers get every event.
# Needs: wrk (apt-get install -y wrk), curl, python3. Loopback only; bounded in time.
# Usage: scripts/load-test.sh   (env: FRAMES=1500 DURATION=20s CONNECTIONS=32 SUBSCRIBERS=100)
set -euo pipefail
cd "$(dirname "$0")/.."

FRAMES=${FRAMES:-1500}
DURATION=${DURATION:-20s}
CONNECTIONS=${CONNECTIONS:-32}
SUBSCRIBERS=${SUBSCRIBERS:-100}
command -v wrk > /dev/null || { echo "wrk is missing: apt-get install -y wrk"; exit 1; }

nice cargo build --release --bin recmv
BIN=target/release/recmv
WORK=$(mktemp -d)
SERVER_PID=
SUB_PIDS=()
cleanup() {
    for p in "${SUB_PIDS[@]}"; do kill "$p" 2>/dev/null || true; done
    if [ -n "$SERVER_PID" ]; then kill "$SERVER_PID" 2>/dev/null || true; wait "$SERVER_PID" 2>/dev/null || true; fi
    rm -rf "$WORK"
}
trap cleanup EXIT

# A capture of FRAMES frames of 64x48: black images, a person-shaped patch of upper clothes and pants.
python3 - "$WORK/capture.zip" "$FRAMES" <<'PY'
import json, math, struct, sys, zipfile, zlib
out, n = sys.argv[1], int(sys.argv[2])
w, h = 64, 48
def png(width, height, channels, pixel):
    rows = b"".join(b"\x00" + b"".join(pixel(x, y) for x in range(width)) for y in range(height))
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    color = 2 if channels == 3 else 0
    ihdr = struct.pack(">IIBBBBB", width, height, 8, color, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b"")
image = png(w, h, 3, lambda x, y: b"\x5a\x5a\x5a")
parsing = png(w, h, 1, lambda x, y: bytes([4 if 24 <= x < 40 and 8 <= y < 24 else 6 if 24 <= x < 40 and 24 <= y < 40 else 0]))
frames = []
with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
    for i in range(n):
        z.writestr(f"frames/{i:06d}.png", image)
        z.writestr(f"parsing/{i:06d}.png", parsing)
        pose = [0.0] * 72
        pose[0] = math.pi
        pose[16 * 3 + 2] = -0.3 * math.sin(i / 10.0)
        frames.append({"image": f"frames/{i:06d}.png", "parsing": f"parsing/{i:06d}.png",
                       "pose": pose, "trans": [0.0, 0.0, 3.0]})
    z.writestr("capture.json", json.dumps({
        "format": "recmv-capture/1", "fps": 25, "image_size": [w, h],
        "camera": {"fx": 60.0, "fy": 60.0, "cx": 32.0, "cy": 24.0},
        "body": {"model": "open-body-v1", "betas": [0.0] * 10},
        "parsing": {"scheme": "atr"},
        "garments": ["long_sleeve_upper", "long_pants"],
        "frames": frames}))
PY

# One job at a time on one thread: the job's budget is what the issue measures against.
RUST_LOG=warn "$BIN" serve --bind 127.0.0.1:0 --data-dir "$WORK/var" --database-url "sqlite://$WORK/var/recmv.db" \
    --workers 1 --total-threads 1 --max-concurrent-requests 4096 > "$WORK/stdout" 2> "$WORK/stderr" &
SERVER_PID=$!
BASE=
for _ in $(seq 1 100); do
    BASE=$(sed -n 's/^recmv listening on //p' "$WORK/stdout")
    [ -n "$BASE" ] && break
    sleep 0.1
done
[ -n "$BASE" ] || { echo "server did not start"; cat "$WORK/stderr"; exit 1; }

CAP=$(curl -sf -X POST -H 'content-type: application/zip' --data-binary @"$WORK/capture.zip" "$BASE/v1/captures" |
    python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
JOB=$(curl -sf -X POST -H 'content-type: application/json' \
    -d "{\"capture_id\":\"$CAP\",\"preset\":\"high\",\"threads\":1}" "$BASE/v1/jobs" |
    python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
status() { curl -sf "$BASE/v1/jobs/$JOB" | python3 -c 'import json,sys; print(json.load(sys.stdin)["status"])'; }
for _ in $(seq 1 100); do [ "$(status)" = running ] && break; sleep 0.1; done
echo "capture $CAP ($FRAMES frames), job $JOB: $(status)"

for i in $(seq 1 "$SUBSCRIBERS"); do
    curl -sN --max-time 600 "$BASE/v1/jobs/$JOB/events" > "$WORK/sse-$i.txt" &
    SUB_PIDS+=($!)
done
sleep 1

wrk -t2 -c"$CONNECTIONS" -d"$DURATION" --latency "$BASE/v1/jobs/$JOB" | tee "$WORK/wrk.txt"
AFTER=$(status)
echo "job status when wrk ended: $AFTER"

for _ in $(seq 1 3000); do [ "$(status)" = succeeded ] && break; sleep 0.2; done
for p in "${SUB_PIDS[@]}"; do wait "$p" || true; done
SUB_PIDS=()
curl -sN --max-time 30 "$BASE/v1/jobs/$JOB/events" > "$WORK/sse-all.txt"
TOTAL=$(grep -c '^id:' "$WORK/sse-all.txt")
COMPLETE=0
for i in $(seq 1 "$SUBSCRIBERS"); do
    if cmp -s <(grep '^id:' "$WORK/sse-$i.txt") <(grep '^id:' "$WORK/sse-all.txt") &&
        grep -q '^event: terminal' "$WORK/sse-$i.txt"; then
        COMPLETE=$((COMPLETE + 1))
    fi
done

RPS=$(awk '/^Requests\/sec/ {print $2}' "$WORK/wrk.txt")
P99=$(awk '$1 == "99%" {print $2}' "$WORK/wrk.txt")
P99_MS=$(python3 -c "import sys; v=sys.argv[1]; print(float(v[:-2]) if v.endswith('ms') else float(v[:-2])/1000 if v.endswith('us') else float(v[:-1])*1000)" "$P99")
NON2XX=$(awk '/Non-2xx/ {print $NF}' "$WORK/wrk.txt")
echo "RESULT requests/s=$RPS p99=${P99_MS}ms non2xx=${NON2XX:-0} job_during_load=$AFTER events=$TOTAL subscribers_complete=$COMPLETE/$SUBSCRIBERS"
python3 -c "import sys; sys.exit(0 if float('$RPS') >= 2000 and $P99_MS < 50 and $COMPLETE == $SUBSCRIBERS and '${NON2XX:-0}' == '0' and '$AFTER' == 'running' else 1)" ||
    { echo "FAILED the targets"; exit 1; }
echo "PASSED the targets"
