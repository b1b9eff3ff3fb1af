#!/usr/bin/env bash
# Fidelity table on synthetic captures: for each outfit, motion and noise level, synthesize a capture,
# reconstruct it and evaluate it against the truth. Usage: scripts/fidelity-table.sh [OUT_DIR] [FRAMES]
# RECMV_RECONSTRUCT_FLAGS=--no-curves gives the template baseline with the same skinning; SEED (default 7, the
# issues' table) picks the captures, so that results are measured on seeds nothing was tuned on.
set -euo pipefail
out=${1:-target/fidelity}
frames=${2:-60}
bin=${RECMV_BIN:-target/release/recmv}
seed=${SEED:-7}
mkdir -p "$out"
# IoU_gt is the truth's own IoU against the same (noisy) labels: what a perfect result would score.
printf '%-36s %-7s %-5s %-20s %8s %8s %8s %8s %8s\n' outfit motion noise garment CD_cm CCVdiff accel IoU IoU_gt
for outfit in long_sleeve_upper,long_pants dress short_sleeve_upper,skirt; do
  for motion in rotate walk; do
    for noise in 0 1; do
      dir="$out/${outfit//,/+}-$motion-n$noise"
      "$bin" synth --out "$dir/capture" --garments "$outfit" --motion "$motion" --noise "$noise" --frames "$frames" --seed "$seed" >/dev/null
      # A result folder holds stage checkpoints that a rerun would resume from: start afresh.
      rm -rf "$dir/result"
      # shellcheck disable=SC2086
      "$bin" reconstruct "$dir/capture" --garments "$outfit" ${RECMV_RECONSTRUCT_FLAGS:-} --out "$dir/result" >/dev/null 2>&1
      "$bin" eval --result "$dir/result" --gt "$dir/capture/gt" --frame-stride 3 >/dev/null
      python3 - "$dir/result/eval.json" "$outfit" "$motion" "$noise" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
for g in r["garments"]:
    iou, ceiling = (g.get(k) for k in ("iou_mean", "iou_truth_mean"))
    cell = lambda v: f'{"-" if v is None else round(v, 3)!s:>8}'
    print(f'{sys.argv[2]:<36} {sys.argv[3]:<7} {sys.argv[4]:<5} {g["name"]:<20} {g["cd_cm_mean"]:8.3f} {g["ccv_cm_diff"]:8.3f} {g["accel_cm_result"]:8.3f} {cell(iou)} {cell(ceiling)}')
for c in r.get("curves", []):
    posed = c.get("posed_cm")
    print(f'{"":<50} curve {c["garment"] + " " + c["curve"]:<31} canonical {c["error_cm"]:6.2f}  posed {"-" if posed is None else f"{posed:6.2f}"}')
PY
    done
  done
done
