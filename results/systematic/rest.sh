#!/usr/bin/env bash
# The steps of queue.sh not measured yet, most wanted first (each skipped when its output exists; a training
# resumes from its checkpoint). Needs the store of queue.sh (runs/motion.h5). Run from anywhere:
#   bash results/systematic/rest.sh
QUEUE_FUNCTIONS_ONLY=1 source "$(dirname "${BASH_SOURCE[0]}")/queue.sh"
log "rest: start"
train_dw 0.5 6 paper runs/sys/dw_k6_s0.5_paper
run_s9 0.5 runs/sys/s0.5/dw_full_k6_paper --method densewarper --input sparse --interval 6 --checkpoint runs/sys/dw_k6_s0.5_paper
train_dw 0.5 6 official runs/sys/dw_k6_s0.5_official
run_s9 0.5 runs/sys/s0.5/dw_full_k6_official --method densewarper --input sparse --interval 6 --checkpoint runs/sys/dw_k6_s0.5_official
train_ada 0.25 "--input sparse --interval 1" runs/sys/ada_sparse_k1_s0.25
run_s9 0.25 runs/sys/s0.25/ada_sparse_k1 --method adafuse --input sparse --interval 1 --checkpoint runs/sys/ada_sparse_k1_s0.25
train_dw 0.25 6 paper runs/sys/dw_k6_s0.25_paper
run_s9 0.25 runs/sys/s0.25/dw_full_k6_paper --method densewarper --input sparse --interval 6 --checkpoint runs/sys/dw_k6_s0.25_paper
train_dw 0.25 1 official runs/sys/dw_k1_s0.25_official
run_s9 0.25 runs/sys/s0.25/dw_full_k1_official --method densewarper --input sparse --interval 1 --checkpoint runs/sys/dw_k1_s0.25_official
log "rest: finished"
