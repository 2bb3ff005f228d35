#!/usr/bin/env bash
# The systematic-detector grid of results/systematic.md: store, trainings and S9 evaluations one after another;
# each step resumes or is skipped when its output exists. Run from the repository root: bash results/systematic/queue.sh
set -u
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
D=.venv/bin/dwbench
[ -f runs/motion.h5 ] || $D prepare motion --motion-dir ../shared/data/h36m_motion --source gt --source synthetic:sb-like \
    --source synthetic:sb-systematic,share=0.25 --source synthetic:sb-systematic,share=0.5 --jobs 2 --quiet --out runs/motion.h5
log() { echo "$(date +%T) $*" >> runs/queue_sys.log; }
train_dw() {  # share interval recipe out
  local src="synthetic:sb-systematic,share=$1" k=$2 recipe=$3 out=$4
  local extra
  if [ "$k" = 1 ]; then extra="--epochs 1 --max-steps 400 --val-every 50 --option val_stride=128"
  else extra="--epochs 3 --val-every 75 --option val_stride=32"; fi
  if [ "$recipe" = paper ]; then
    if [ "$k" = 1 ]; then extra="$extra --lr 1e-3"; else extra="$extra --lr 1e-4"; fi
    extra="$extra --option fusion=paper"
  else extra="$extra --lr 1e-4 --option fusion=official --option loss_target=own-frame"; fi
  [ -f "$out/model.pt" ] && return 0
  log "train $out"
  $D train --method densewarper --store runs/motion.h5 --source "$src" --input sparse --interval "$k" $extra \
      --batch-size 4 --option group_stride=20 --option max_val_sequences=30 --quiet --out "$out" >> runs/queue_sys.log 2>&1 \
      || { log "stopped at $out (rerun this script to resume)"; exit 1; }
  log "done $out"
}
run_s9() {  # share out args...
  mkdir -p "$(dirname "$2")"
  local src="synthetic:sb-systematic,share=$1" out=$2; shift 2
  [ -f "$out/metrics.json" ] && return 0
  log "run $out"
  $D run --store runs/motion.h5 --source "$src" --eval-stride 16 "$@" --quiet --out "$out" >> runs/queue_sys.log 2>&1 \
      || { log "stopped at $out (rerun this script to resume)"; exit 1; }
  log "done $out"
}
train_ada() {  # share input-args out
  local src="synthetic:sb-systematic,share=$1" out=$3
  [ -f "$out/model.pt" ] && return 0
  log "train $out"
  $D train --method adafuse --store runs/motion.h5 --source "$src" $2 --option loss=smooth2d \
      --option val_frames=256 --val-every 50 --max-steps 300 --quiet --out "$out" >> runs/queue_sys.log 2>&1 \
      || { log "stopped at $out (rerun this script to resume)"; exit 1; }
  log "done $out"
}
baselines() {  # share interval (run folders under runs/sys/sS/)
  local s=$1 k=$2 R=runs/sys/s$1
  run_s9 "$s" "$R/alg_sparse_k$k" --method triangulate --option weighted=false --input sparse --interval "$k"
  run_s9 "$s" "$R/tri_linear_k$k" --method triangulate --fill linear --input sparse --interval "$k"
  run_s9 "$s" "$R/slerp_k$k" --method interp-slerp --input sync --interval "$k"
  run_s9 "$s" "$R/dw_none_k$k" --method densewarper --option ablation=none --input sparse --interval "$k"
  run_s9 "$s" "$R/dw_fusion_k$k" --method densewarper --option ablation=fusion --input sparse --interval "$k"
}
# Sourced with QUEUE_FUNCTIONS_ONLY=1, the file defines the steps and runs none (to run a chosen few by hand).
[ "${QUEUE_FUNCTIONS_ONLY:-0}" = 1 ] && return 0
for s in 0.5 0.25; do
  R=runs/sys/s$s
  run_s9 $s $R/alg_full --method triangulate --option weighted=false --input full
  run_s9 $s $R/tri_full --method triangulate --input full
  baselines $s 1
done
train_dw 0.5 1 paper runs/sys/dw_k1_s0.5_paper
run_s9 0.5 runs/sys/s0.5/dw_full_k1_paper --method densewarper --input sparse --interval 1 --checkpoint runs/sys/dw_k1_s0.5_paper
train_dw 0.5 1 official runs/sys/dw_k1_s0.5_official
run_s9 0.5 runs/sys/s0.5/dw_full_k1_official --method densewarper --input sparse --interval 1 --checkpoint runs/sys/dw_k1_s0.5_official
train_ada 0.5 "--input sparse --interval 1" runs/sys/ada_sparse_k1_s0.5
run_s9 0.5 runs/sys/s0.5/ada_sparse_k1 --method adafuse --input sparse --interval 1 --checkpoint runs/sys/ada_sparse_k1_s0.5
train_dw 0.25 1 paper runs/sys/dw_k1_s0.25_paper
run_s9 0.25 runs/sys/s0.25/dw_full_k1_paper --method densewarper --input sparse --interval 1 --checkpoint runs/sys/dw_k1_s0.25_paper
train_ada 0.5 "--input full" runs/sys/ada_full_s0.5
run_s9 0.5 runs/sys/s0.5/ada_full --method adafuse --input full --checkpoint runs/sys/ada_full_s0.5
for s in 0.5 0.25; do baselines $s 6; done
train_dw 0.5 6 paper runs/sys/dw_k6_s0.5_paper
run_s9 0.5 runs/sys/s0.5/dw_full_k6_paper --method densewarper --input sparse --interval 6 --checkpoint runs/sys/dw_k6_s0.5_paper
train_dw 0.25 1 official runs/sys/dw_k1_s0.25_official
run_s9 0.25 runs/sys/s0.25/dw_full_k1_official --method densewarper --input sparse --interval 1 --checkpoint runs/sys/dw_k1_s0.25_official
train_dw 0.5 6 official runs/sys/dw_k6_s0.5_official
run_s9 0.5 runs/sys/s0.5/dw_full_k6_official --method densewarper --input sparse --interval 6 --checkpoint runs/sys/dw_k6_s0.5_official
run_s9 0.5 runs/sys/s0.5/dw_ref_fusion --method densewarper --option ablation=fusion --input full
log "queue finished"
