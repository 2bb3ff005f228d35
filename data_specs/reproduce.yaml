# The built-in sweep of `dwbench reproduce` (dwbench/reproduce.py): every table of the paper a store allows.
#
# Each entry of `tables` is one table kind of `dwbench report` (`metrics`: which errors it is reported in) with
# the grid(s) of cells that fill it (the grid syntax of `dwbench sweep`, dwbench/sweep.py). Two source
# placeholders are resolved against the store: `source: all` = every 2D source it holds (the per-action tables are
# given for each), `source: main` = the source of the paper's other tables (SimpleBaseline: a `sb`/`synthetic:sb-like`
# source if present, else CPN, else the first non-GT one, else `gt`). Cells shared by tables (same configuration,
# same hash) run once. Methods absent from the registry (e.g. densewarper before it lands) are skipped with a note.
run:
  split: test
train:
  adafuse: {width: cpu}
# `--quick`: a few training steps, about 1/4 of each clip's frames scored (small enough for 2 cores in minutes).
quick:
  run: {eval_stride: 4}
  # ...or a larger stride, so that at most about this many test frames are scored per cell (a store of all of
  # S9's motion holds ~60,000 test frames: stride 200 there; DenseWarper costs ~0.27 s a block group on 2 cores)
  eval_frames: 300
  # its trainings are a few steps each: one CPU apiece, so that they run side by side
  train_cpus: 1
  train:
    max_steps: 4
    epochs: 1
    checkpoint_every: 2
    interp-mcc: {frame_stride: 25, max_val_sequences: 1}
    adafuse: {frame_stride: 50, val_frames: 8}
    densewarper: {}
tables:
  - name: per-action
    metrics: [mpjpe, p-mpjpe]
    grid:
      - {method: [triangulate, adafuse, densewarper], input: [full, sparse], interval: 1, source: all}
      - {method: triangulate, weighted: false, input: [full, sparse], interval: 1, source: all}   # "Algebraic"
      # DenseWarper's Full references: the same decoder and DLT (and fusion) on every view at every frame
      - {method: densewarper, ablation: [none, fusion], input: full, interval: 1, source: all}
      - {method: [interp-linear, interp-slerp, interp-mcc, adafuse], input: sync, interval: 1, source: all}
  - name: interval
    metrics: [mpjpe]
    grid:
      - {method: [triangulate, adafuse, densewarper], input: sparse, interval: [1, 6, 12], source: main}
      - {method: triangulate, weighted: false, input: sparse, interval: [1, 6, 12], source: main}
      - {method: [interp-slerp, interp-mcc], input: sync, interval: [1, 6, 12], source: main}
  - name: nonuniform
    metrics: [mpjpe]
    grid:
      - {method: [triangulate, densewarper], input: sparse, window: [6, 10, 12], source: main}
      - {method: [triangulate, densewarper], input: sparse, interval: 1, source: main}   # uniform: window 4
  - name: ablation
    metrics: [mpjpe]
    grid:
      - {method: densewarper, input: sparse, interval: 1, ablation: [none, fusion, full], source: main}
  - name: efficiency
    metrics: [mpjpe]
    grid:
      - {method: [triangulate, adafuse, densewarper], input: [full, sparse], interval: 1, source: main}
      - {method: triangulate, weighted: false, input: [full, sparse], interval: 1, source: main}
      # the sliding window run capture by capture: the per-capture latency column
      - {method: densewarper, stream: true, input: sparse, interval: 1, source: main}
      - {method: [interp-slerp, interp-mcc, adafuse], input: sync, interval: 1, source: main}
