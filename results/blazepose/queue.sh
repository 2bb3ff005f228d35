#!/usr/bin/env bash
# The render:blazepose grid of results/blazepose.md: store, characterisation, trainings and S9 evaluations one after
# another; each step resumes or is skipped when its output exists. Run from the repository root:
#   bash results/blazepose/queue.sh
set -u
cd "$(dirname "$0")/../.."
D=.venv/bin/dwbench
S=render:blazepose
ST=runs/blazepose.h5
R=runs/bp
mkdir -p $R
log() { echo "$(date +%T) $*" >> runs/queue_bp.log; }
if [ ! -f $ST ]; then
  log "prepare $ST"
  $D prepare motion --motion-dir ../shared/data/h36m_motion --subjects S1,S5,S9 --max-frames 100 --source gt --source $S --jobs 2 \
      --quiet --out $ST >> runs/queue_bp.log 2>&1 || exit 1
  log "done $ST"
fi
[ -f $R/characterise_S9.json ] || .venv/bin/python benchmarks/characterise_source.py --store $ST --source $S \
    > $R/characterise_S9.json 2>> runs/queue_bp.log
train_dw() {  # interval recipe out
  local k=$1 recipe=$2 out=$3 extra
  # 100-frame clips: many epochs, the step budget decides (400 steps of batch 4 at group_stride 5)
  if [ "$k" = 1 ]; then extra="--epochs 100 --max-steps 400 --val-every 50 --option val_stride=16"
  else extra="--epochs 100 --max-steps 400 --val-every 50 --option val_stride=8"; fi
  if [ "$recipe" = paper ]; then
    if [ "$k" = 1 ]; then extra="$extra --lr 1e-3"; else extra="$extra --lr 1e-4"; fi
    extra="$extra --option fusion=paper"
  else extra="$extra --lr 1e-4 --option fusion=official --option loss_target=own-frame"; fi
  [ -f "$out/model.pt" ] && return 0
  log "train $out"
  $D train --method densewarper --store $ST --source $S --input sparse --interval "$k" $extra \
      --batch-size 4 --option group_stride=5 --option max_val_sequences=30 --quiet --out "$out" >> runs/queue_bp.log 2>&1 \
      || { log "stopped at $out (rerun this script to resume)"; exit 1; }
  log "done $out"
}
run_s9() {  # out args...
  local out=$1; shift
  [ -f "$out/metrics.json" ] && return 0
  log "run $out"
  $D run --store $ST --source $S --eval-stride 1 "$@" --quiet --out "$out" >> runs/queue_bp.log 2>&1 \
      || { log "stopped at $out (rerun this script to resume)"; exit 1; }
  log "done $out"
}
train_ada() {  # input-args out
  local out=$2
  [ -f "$out/model.pt" ] && return 0
  log "train $out"
  $D train --method adafuse --store $ST --source $S $1 --option loss=smooth2d --epochs 100 \
      --option val_frames=256 --val-every 50 --max-steps 300 --quiet --out "$out" >> runs/queue_bp.log 2>&1 \
      || { log "stopped at $out (rerun this script to resume)"; exit 1; }
  log "done $out"
}
baselines() {  # interval
  local k=$1
  run_s9 $R/alg_sparse_k$k --method triangulate --option weighted=false --input sparse --interval "$k"
  run_s9 $R/tri_linear_k$k --method triangulate --fill linear --input sparse --interval "$k"
  run_s9 $R/slerp_k$k --method interp-slerp --input sync --interval "$k"
  run_s9 $R/dw_none_k$k --method densewarper --option ablation=none --input sparse --interval "$k"
  run_s9 $R/dw_fusion_k$k --method densewarper --option ablation=fusion --input sparse --interval "$k"
}
run_s9 $R/alg_full --method triangulate --option weighted=false --input full
run_s9 $R/tri_full --method triangulate --input full
baselines 1
train_dw 1 paper $R/dw_k1_paper
run_s9 $R/dw_full_k1_paper --method densewarper --input sparse --interval 1 --checkpoint $R/dw_k1_paper
train_ada "--input sparse --interval 1" $R/ada_sparse_k1
run_s9 $R/ada_sparse_k1_eval --method adafuse --input sparse --interval 1 --checkpoint $R/ada_sparse_k1
train_dw 1 official $R/dw_k1_official
run_s9 $R/dw_full_k1_official --method densewarper --input sparse --interval 1 --checkpoint $R/dw_k1_official
baselines 6
train_dw 6 paper $R/dw_k6_paper
run_s9 $R/dw_full_k6_paper --method densewarper --input sparse --interval 6 --checkpoint $R/dw_k6_paper
train_ada "--input full" $R/ada_full
run_s9 $R/ada_full_eval --method adafuse --input full --checkpoint $R/ada_full
run_s9 $R/dw_ref_fusion --method densewarper --option ablation=fusion --input full
train_dw 6 official $R/dw_k6_official
run_s9 $R/dw_full_k6_official --method densewarper --input sparse --interval 6 --checkpoint $R/dw_k6_official
log "queue finished"
