# Published numbers of DenseWarper (Li et al., ICLR 2026), transcribed from ../shared/specs/paper.md,
# read by `dwbench report --paper` (dwbench/report/tables.py).
#
# Each result is keyed by: table, dataset (h36m | 3dhp), source (2D source: gt | cpn | sb = SimpleBaseline),
# method (a label of `methods` below), input_type (Full | Interp | Sparse | Single), metric
# (mpjpe | p-mpjpe | ...), plus interval / window / ablation where the table varies them.
# `avg` is the paper's average over the 15 actions; `per_action` lists the 15 values in the paper's column
# order (data_specs/h36m_actions.yaml) where the paper prints them.
# `note` marks what the digest does not state and was inferred here.

methods:
  DenseWarper: {aliases: [ours, densewarper, dense-warper, dw]}
  Adafuse: {aliases: [adafuse]}
  Adafuse+MCC: {aliases: [adafuse+mcc, adafuse-mcc, mcc]}
  Adafuse+SLERP: {aliases: [adafuse+slerp, adafuse-slerp, slerp]}
  PPT: {aliases: [ppt]}
  PPT+SLERP: {aliases: [ppt+slerp, ppt-slerp]}
  Sgraformer: {aliases: [sgraformer]}
  Algebraic: {aliases: [algebraic, triangulate, algebraic-triangulation]}
  Volumetric: {aliases: [volumetric]}
  GLA-GCN: {aliases: [gla-gcn, glagcn]}
  KTP-Former: {aliases: [ktp-former, ktpformer]}

results:
  # --- Human3.6M, 2D = GT (MPJPE) ---
  - {table: main, dataset: h36m, source: gt, metric: mpjpe, method: Adafuse, input_type: Full, avg: 23.7}
  - {table: main, dataset: h36m, source: gt, metric: mpjpe, method: Adafuse+MCC, input_type: Interp, avg: 23.8}
  - {table: main, dataset: h36m, source: gt, metric: mpjpe, method: Adafuse+SLERP, input_type: Interp, avg: 23.5}
  - {table: main, dataset: h36m, source: gt, metric: mpjpe, method: Adafuse, input_type: Sparse, avg: 25.4}
  - {table: main, dataset: h36m, source: gt, metric: mpjpe, method: PPT, input_type: Full, avg: 25.2}
  - {table: main, dataset: h36m, source: gt, metric: mpjpe, method: PPT, input_type: Sparse, avg: 26.4}
  - {table: main, dataset: h36m, source: gt, metric: mpjpe, method: DenseWarper, input_type: Sparse, avg: 21.3,
     per_action: [23.2, 22.5, 21.0, 21.9, 20.5, 21.2, 20.5, 22.0, 21.2, 19.7, 21.4, 20.5, 22.1, 21.8, 20.7]}

  # --- Human3.6M, 2D = CPN (MPJPE) ---
  - {table: main, dataset: h36m, source: cpn, metric: mpjpe, method: Adafuse, input_type: Full, avg: 35.8}
  - {table: main, dataset: h36m, source: cpn, metric: mpjpe, method: Adafuse+MCC, input_type: Interp, avg: 34.4,
     note: "input type not printed for this source; Interp as for GT"}
  - {table: main, dataset: h36m, source: cpn, metric: mpjpe, method: Adafuse+SLERP, input_type: Interp, avg: 35.3,
     note: "input type not printed for this source; Interp as for GT"}
  - {table: main, dataset: h36m, source: cpn, metric: mpjpe, method: Adafuse, input_type: Sparse, avg: 36.9}
  - {table: main, dataset: h36m, source: cpn, metric: mpjpe, method: Sgraformer, input_type: Full, avg: 35.4}
  - {table: main, dataset: h36m, source: cpn, metric: mpjpe, method: DenseWarper, input_type: Sparse, avg: 33.6}

  # --- Human3.6M, 2D = SimpleBaseline (MPJPE) ---
  - {table: main, dataset: h36m, source: sb, metric: mpjpe, method: Adafuse, input_type: Full, avg: 28.1,
     per_action: [28.3, 29.9, 25.3, 29.5, 26.9, 26.4, 27.0, 28.1, 28.7, 32.1, 27.8, 28.8, 26.7, 29.6, 25.5]}
  - {table: main, dataset: h36m, source: sb, metric: mpjpe, method: Adafuse+MCC, input_type: Interp, avg: 28.0,
     note: "input type not printed for this source; Interp as for GT"}
  - {table: main, dataset: h36m, source: sb, metric: mpjpe, method: Adafuse+SLERP, input_type: Interp, avg: 28.1,
     note: "input type not printed for this source; Interp as for GT"}
  - {table: main, dataset: h36m, source: sb, metric: mpjpe, method: Adafuse, input_type: Sparse, avg: 29.5,
     per_action: [29.9, 30.6, 26.1, 31.2, 27.9, 27.4, 27.7, 30.2, 29.7, 32.3, 28.5, 29.8, 30.8, 31.0, 29.0]}
  - {table: main, dataset: h36m, source: sb, metric: mpjpe, method: Algebraic, input_type: Full, avg: 27.5}
  - {table: main, dataset: h36m, source: sb, metric: mpjpe, method: Volumetric, input_type: Full, avg: 26.7}
  - {table: main, dataset: h36m, source: sb, metric: mpjpe, method: Sgraformer, input_type: Full, avg: 24.3}
  - {table: main, dataset: h36m, source: sb, metric: mpjpe, method: DenseWarper, input_type: Sparse, avg: 22.3,
     per_action: [21.2, 24.7, 19.7, 23.0, 19.8, 21.6, 19.0, 21.6, 22.9, 31.2, 21.6, 23.2, 21.7, 23.4, 19.8]}

  # --- Human3.6M, 2D = SimpleBaseline (P-MPJPE) ---
  - {table: main, dataset: h36m, source: sb, metric: p-mpjpe, method: Adafuse, input_type: Full, avg: 20.7}
  - {table: main, dataset: h36m, source: sb, metric: p-mpjpe, method: Adafuse+MCC, input_type: Interp, avg: 20.7,
     note: "input type not printed; Interp as for GT"}
  - {table: main, dataset: h36m, source: sb, metric: p-mpjpe, method: Adafuse+SLERP, input_type: Interp, avg: 20.7,
     note: "input type not printed; Interp as for GT"}
  - {table: main, dataset: h36m, source: sb, metric: p-mpjpe, method: Adafuse, input_type: Sparse, avg: 21.7}
  - {table: main, dataset: h36m, source: sb, metric: p-mpjpe, method: Sgraformer, input_type: Full, avg: 19.9,
     note: "input type not printed; Full as in the MPJPE table"}
  - {table: main, dataset: h36m, source: sb, metric: p-mpjpe, method: DenseWarper, input_type: Sparse, avg: 19.4}

  # --- MPI-INF-3DHP, 2D = SimpleBaseline (MPJPE) ---
  - {table: 3dhp, dataset: 3dhp, source: sb, metric: mpjpe, method: Adafuse, input_type: Full, avg: 78.57}
  - {table: 3dhp, dataset: 3dhp, source: sb, metric: mpjpe, method: Adafuse+SLERP, input_type: Interp, avg: 83.37,
     note: "input type not printed; Interp as for Human3.6M"}
  - {table: 3dhp, dataset: 3dhp, source: sb, metric: mpjpe, method: PPT, input_type: Full, avg: 106.30,
     note: "input type not printed; Full assumed"}
  - {table: 3dhp, dataset: 3dhp, source: sb, metric: mpjpe, method: PPT+SLERP, input_type: Interp, avg: 110.34,
     note: "input type not printed; Interp assumed"}
  - {table: 3dhp, dataset: 3dhp, source: sb, metric: mpjpe, method: GLA-GCN, input_type: Single, avg: 75.00}
  - {table: 3dhp, dataset: 3dhp, source: sb, metric: mpjpe, method: KTP-Former, input_type: Single, avg: 67.59,
     note: "input type not printed; KTPFormer is a single-view lifting method"}
  - {table: 3dhp, dataset: 3dhp, source: sb, metric: mpjpe, method: DenseWarper, input_type: Sparse, avg: 65.89}

  # --- Ablation, 2D = SimpleBaseline (MPJPE); ablation: none | fusion (spatial fusion only) | full ---
  - {table: ablation, dataset: h36m, source: sb, metric: mpjpe, method: DenseWarper, input_type: Sparse, ablation: none, avg: 36.06}
  - {table: ablation, dataset: h36m, source: sb, metric: mpjpe, method: DenseWarper, input_type: Sparse, ablation: fusion, avg: 31.54}
  - {table: ablation, dataset: h36m, source: sb, metric: mpjpe, method: DenseWarper, input_type: Sparse, ablation: full, avg: 22.28}
  - {table: ablation, dataset: 3dhp, source: sb, metric: mpjpe, method: DenseWarper, input_type: Sparse, ablation: none, avg: 94.46}
  - {table: ablation, dataset: 3dhp, source: sb, metric: mpjpe, method: DenseWarper, input_type: Sparse, ablation: fusion, avg: 88.63}
  - {table: ablation, dataset: 3dhp, source: sb, metric: mpjpe, method: DenseWarper, input_type: Sparse, ablation: full, avg: 65.89}

  # --- Sampling interval k (Human3.6M, MPJPE) ---
  - {table: interval, dataset: h36m, source: sb, metric: mpjpe, method: DenseWarper, input_type: Sparse, interval: 1,
     interval_ms: 20, avg: 22.3, note: "source not printed; sb inferred (k=1 equals the SimpleBaseline row)"}
  - {table: interval, dataset: h36m, source: sb, metric: mpjpe, method: DenseWarper, input_type: Sparse, interval: 6,
     interval_ms: 120, avg: 39.92, note: "source not printed; sb inferred"}
  - {table: interval, dataset: h36m, source: sb, metric: mpjpe, method: DenseWarper, input_type: Sparse, interval: 12,
     interval_ms: 240, avg: 69.84, note: "source not printed; sb inferred"}

  # --- Non-uniform window x (Human3.6M, MPJPE); max_interval_ms is the paper's "max non-uniform interval" ---
  - {table: nonuniform, dataset: h36m, source: sb, metric: mpjpe, method: DenseWarper, input_type: Sparse, window: 4,
     max_interval_ms: 20, avg: 22.3, note: "window 4 = uniform interleaving; source sb inferred"}
  - {table: nonuniform, dataset: h36m, source: sb, metric: mpjpe, method: DenseWarper, input_type: Sparse, window: 6,
     max_interval_ms: 40, avg: 26.77, note: "source sb inferred"}
  - {table: nonuniform, dataset: h36m, source: sb, metric: mpjpe, method: DenseWarper, input_type: Sparse, window: 10,
     max_interval_ms: 120, avg: 29.99, note: "source sb inferred"}
  - {table: nonuniform, dataset: h36m, source: sb, metric: mpjpe, method: DenseWarper, input_type: Sparse, window: 12,
     max_interval_ms: 160, avg: 31.58, note: "source sb inferred"}

  # --- Efficiency (2D backbone included) ---
  - {table: efficiency, dataset: h36m, method: DenseWarper, input_type: Sparse, params_m: 76.51, gflops: 111.36,
     latency_ms: 44.51}
  - {table: efficiency, dataset: h36m, method: Adafuse, input_type: Full, params_m: 69.66, gflops: 204.26,
     latency_ms: 96.03, note: "input type not printed; Full assumed"}

# Appendix table "Experimental parameter settings" (training setup; not a result, kept for completeness).
training:
  - {method: Adafuse, variants: [Adafuse+MCC, Adafuse+SLERP], loss: MSE, lr: 1.0e-4, epochs: 50, batch: 4, optimizer: Adam}
  - {method: PPT, variants: [PPT+MCC, PPT+SLERP], loss: 2dSmoothLoss, lr: 1.0e-3, epochs: 200, batch: 32, optimizer: Adam}
  - {method: DenseWarper, loss: 2dSmoothLoss, lr: 1.0e-3, epochs: 50, batch: 4, optimizer: Adam}
