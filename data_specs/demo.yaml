# The grid of `dwbench demo` (dwbench/demo.py): the whole benchmark, small, on the embedded sample (S1 train,
# S9 test; GT 2D and the synthetic `sb-like` detector). The format is reproduce.yaml's: each table of the demo
# (`dwbench report` kind) with the grid(s) of the cells that fill it, in the grid syntax of `dwbench sweep`;
# `source: all` = every 2D source of the store, `source: main` = the detector (`synthetic:sb-like`). A cell listed
# under several tables (same configuration, same hash) runs once. The trainings are minutes, not the paper's 50
# epochs: the numbers show how the methods compare on this sample, not what a full training reaches.
run:
  split: test
# one CPU per training: the brief trainings then run beside each other and beside the runs that need none
train_cpus: 1
train:
  interp-mcc: {max_steps: 100}
  adafuse: {max_steps: 10}
  densewarper: {max_steps: 6, batch_size: 2, group_stride: 2, val_stride: 16, max_val_sequences: 2}
tables:
  # the paper's per-action tables are at interval 1; the interval table shows the rest
  - name: per-action
    metrics: [mpjpe]
    grid:
      - {method: triangulate, input: [full, sparse], interval: 1, source: all}
      - {method: [interp-linear, interp-slerp, interp-mcc], input: sync, interval: 1, source: main}
      - {method: adafuse, input: [full, sparse], interval: 1, eval_stride: 16, source: main}
      - {method: densewarper, input: sparse, interval: 1, ablation: [none, fusion, full], eval_stride: 16,
         source: main}
      # the Full references of the same pipeline: four times the images, same decoder and DLT
      - {method: densewarper, input: full, interval: 1, ablation: [none, fusion], eval_stride: 16, source: main}
  - name: interval
    metrics: [mpjpe]
    grid:
      - {method: triangulate, input: full, interval: 1, source: all}
      - {method: triangulate, input: sparse, interval: [1, 6], source: gt}
      - {method: triangulate, input: sparse, interval: [1, 6, 12], source: main}
      - {method: interp-slerp, input: sync, interval: [1, 6], source: main}
      - {method: [interp-linear, interp-mcc], input: sync, interval: 1, source: main}
      - {method: adafuse, input: [full, sparse], interval: 1, eval_stride: 16, source: main}
      - {method: densewarper, input: sparse, interval: 1, ablation: [none, fusion, full], eval_stride: 16,
         source: main}
  - name: ablation
    metrics: [mpjpe]
    grid:
      - {method: densewarper, input: sparse, interval: 1, ablation: [none, fusion, full], eval_stride: 16,
         source: main}
      - {method: densewarper, input: full, interval: 1, ablation: [none, fusion], eval_stride: 16, source: main}
