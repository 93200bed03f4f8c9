# The paper's ablation (Table 1) on the synthetic world, where the GT is exact:
#   M (monodepth2 baseline) and S (per-region segmentation method), each without and with the
#   bilateral error (BiE), S at T_R = min_area 1000 / 3000 / 5000 (px at 352x1216, scaled with the
#   image area to the working size). Same data, same seeds, same budget for every variant.
#     jdof-pipe ablation -m manifests/ablation-synthetic.yaml            # full study, 3 seeds: ~45 min on 2 cores
#     jdof-pipe ablation -m manifests/ablation-synthetic.yaml --quick    # CI smoke run, well under 5 min
#     jdof-pipe ablation -m manifests/ablation-synthetic.yaml --dry-run  # variants, keys, time plan
# It writes docs/ABLATION.md and docs/ablation.json (--out) and one report.html for the study.
# The rest of the file is an ordinary manifest: `jdof-pipe run all -m` on it runs the paper's
# method (S with BiE, T_R 3000), whose entries the study shares with its s-bie-3000 row.
name: ablation-synthetic
seed: 0
deterministic: true
datasets:
  synthetic: {format: synth}
stages:
  synth:
    params: {width: 416, height: 128, drives: 6, frames_per_drive: 16, test_drives: 1, flow2015_pairs: 10,
             ego_speed: [4.0, 8.0], oncoming_cars: 3, lead_cars: 1, crossing_cars: 2, crossing_ahead: [12.0, 22.0],
             cityscapes_sequences: 0}
  shard:
    params: {dataset: synthetic, split: demo/train_files.txt, width: 416, height: 128, samples_per_shard: 16}
  flow:
    params: {source: dis, dis_preset: medium}
  segment:
    params: {mode: paper, min_area: 3000}
  train:
    # The study's training budget and learning rates, shared by every variant (edit here): 4 epochs of
    # at most 8 steps of batch 4 (32 steps, ~1.8 passes over the 70 training triplets), one mask refresh.
    params: {method: paper, bilateral: true, models: demo, epochs: 4, max_steps_per_epoch: 8, batch_size: 4,
             lr_depth: 0.0001, lr_pose: 0.0001, lr_flow: 0.001, refresh_every: 2, num_workers: 1,
             checkpoint_every: 0}
  export-gt:
    params: {protocol: benchmark, dataset: synthetic, split: demo/test_files.txt}   # dense exact GT
  evaluate-depth:
    params: {protocol: eigen, untrained: true}
  evaluate-flow:
    params: {untrained: true, dis: medium}
  report:
    params: {title: "jdof-pipe ablation (synthetic)"}

ablation:
  seeds: [0, 1, 2]           # train seed_offset values: every variant trains once per seed (mean ± std)
  report_variant: s-bie-3000
  budget_minutes: 150
  threads: 1                 # torch threads: on a shared 2-core machine 2 threads ran 3-10x slower
  # Seconds per optimiser step at 416x128, batch 4, demo nets, 1 thread, measured on the shared 2-core
  # machine under a load of ~4: monodepth2 2.1 (w/o BiE) to 3.1 (with BiE); the paper method ~0.5 plus
  # ~3 per masked copy per sample (the DIS masks give 5.4 copies at T_R 1000, 2.8 at 3000; the plan reads
  # them from the segment entries). Overhead: start-up, the mask refresh and the two evaluations.
  # Planned: ~43 min for the 8 runs of one seed (refreshed masks are assumed to have as many regions as
  # DIS's); 3 seeds: 24 runs.
  estimate: {step_seconds: {paper: 0.5, monodepth2: 2.6}, copy_seconds: 3.0, overhead_seconds: 40,
             shared_seconds: 60}
  variants:                  # the paper's row order
    - {id: m-nobie, label: "M (w/o BiE)", train: {method: monodepth2, bilateral: false}}
    - {id: s-nobie-1000, label: "S (w/o BiE)", train: {method: paper, bilateral: false}, segment: {min_area: 1000}}
    - {id: s-nobie-3000, label: "S (w/o BiE)", train: {method: paper, bilateral: false}, segment: {min_area: 3000}}
    - {id: s-nobie-5000, label: "S (w/o BiE)", train: {method: paper, bilateral: false}, segment: {min_area: 5000}}
    - {id: m-bie, label: "M (with BiE)", train: {method: monodepth2, bilateral: true}}
    - {id: s-bie-1000, label: "S (with BiE)", train: {method: paper, bilateral: true}, segment: {min_area: 1000}}
    - {id: s-bie-3000, label: "S (with BiE)", train: {method: paper, bilateral: true}, segment: {min_area: 3000}}
    - {id: s-bie-5000, label: "S (with BiE)", train: {method: paper, bilateral: true}, segment: {min_area: 5000}}
  quick:                     # --quick: the same study on a tiny world, one step per epoch (CI smoke)
    seeds: [0]
    budget_minutes: 5
    estimate: {step_seconds: {paper: 0.2, monodepth2: 0.4}, copy_seconds: 0.2, overhead_seconds: 2, shared_seconds: 8}
    stages:
      # 192x64, 3 training drives: the smallest world found where DIS masks still have dynamic regions
      synth: {params: {width: 192, height: 64, drives: 4, frames_per_drive: 5, flow2015_pairs: 2}}
      shard: {params: {width: 192, height: 64, samples_per_shard: 3}}
      train: {params: {epochs: 2, refresh_every: 1, max_steps_per_epoch: 1, batch_size: 2, num_workers: 0}}
      evaluate-flow: {params: {dis: ultrafast}}
