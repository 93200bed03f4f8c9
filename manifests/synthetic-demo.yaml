# The demo: a synthetic KITTI-format world with exact ground truth, run end to end on a CPU in a few
# minutes: synth -> shard -> flow (DIS) -> segment, flow-pretrain (FlowNet distilled from DIS) ->
# train (no mask refresh: see the train comment) -> export-gt ->
# evaluate-depth / evaluate-flow (with the untrained nets and DIS side by side) -> report.
#   make demo      (= jdof-pipe run all -m manifests/synthetic-demo.yaml && jdof-pipe results -m ...)
name: synthetic-demo
seed: 0
deterministic: true
datasets:
  synthetic: {format: synth}            # the synth stage's entry is a KITTI raw root
stages:
  synth:
    # 6 short drives with oncoming, crossing (intersection 12-22 m beyond the last position) and lead
    # traffic at city speeds: most moving cars move visibly in the flow (benchmarks/segment_iou.py)
    params: {width: 416, height: 128, drives: 6, frames_per_drive: 16, test_drives: 1, flow2015_pairs: 10,
             ego_speed: [4.0, 8.0], oncoming_cars: 3, lead_cars: 1, crossing_cars: 2, crossing_ahead: [12.0, 22.0]}
    resources: {cpus: 1, mem: 2G, time: "00:20:00"}
  shard:
    params: {dataset: synthetic, split: demo/train_files.txt, width: 416, height: 128, samples_per_shard: 16}
    resources: {cpus: 1, mem: 2G, time: "00:20:00"}
  flow:
    # DIS medium, tracked down to full resolution with 4 px patches at every pixel, no patch mean
    # normalisation (constant lighting here) and a lighter refinement smoothness: at 416x128 the
    # preset smears the cars' flow into their surroundings (chosen on a second world, seed_offset 1;
    # benchmarks/segment_iou.py; the flow stage takes about 20 s instead of 10 s)
    params: {source: dis, dis_preset: medium, dis_finest_scale: 0, dis_patch_size: 4, dis_patch_stride: 1,
             dis_mean_normalization: false, dis_refine_alpha: 10.0}
    resources: {cpus: 1, mem: 2G, time: "00:20:00"}
  segment:
    params: {mode: paper, min_area: 3000}
    resources: {cpus: 1, mem: 2G, time: "00:20:00"}
  flow-pretrain:
    # the FlowNet's cold start for train (flownet_init: pretrain): 300 steps (~1 min) regressing the
    # DIS flow bring its EPE against DIS from 8.2 to 3.7 px. Started at ~0 px instead, the FlowNet
    # could not follow its L_flow target (the synthesised flow grows as depth and pose learn) and that
    # loss term rose on 3 of 4 seeds (benchmarks/demo_seeds.py)
    params: {objective: distill, models: demo, epochs: 100, max_steps: 300, batch_size: 4, lr: 0.001,
             device: cpu}
    resources: {cpus: 2, gpus: 0, mem: 4G, time: "00:20:00"}
  train:
    # the paper's method at demo widths; 4 epochs of at most 10 steps. Two CPU-demo settings (issue 6,
    # benchmarks/depth_oracle.py): max_regions 1 keeps the largest dynamic region per sample (the
    # tuned DIS masks have ~5.6 regions per sample, mostly small; with all of them depth did not learn
    # in 30 steps, with one it does, ~3.6 s per step of 4 on 2 cores), and flow_target initial (L_flow
    # against the cached DIS flow: the untrained FlowNet outputs ~no motion; with DIS the PoseNet's
    # translation points forward within 10 steps). Two cold starts: flownet_init pretrain (the
    # FlowNet distilled from DIS above) and depth_hold_steps 10 (the DepthNet waits while the pose
    # aligns; without it seed offset 2's depth ran to its maximum).
    # refresh_every 0: after 300 distill steps and 20 joint ones the FlowNet's flow is too smooth to
    # segment, so a refresh after epoch 2 left 0 dynamic regions in 70 samples (DIS masks: 369) and
    # made depth worse (seed offset 2: AbsRel 0.540 against 0.435 without it). Refresh itself runs in
    # the tests (tests/test_train_stage.py, tests/test_demo_e2e.py: refresh_every 1).
    params: {method: paper, models: demo, epochs: 4, max_steps_per_epoch: 10, batch_size: 4, lr_depth: 0.001,
             lr_pose: 0.001, lr_flow: 0.001, refresh_every: 0, num_workers: 1, checkpoint_every: 0,
             max_regions: 1, flow_target: initial, flownet_init: pretrain, depth_hold_steps: 10}
    resources: {cpus: 2, gpus: 0, mem: 8G, time: "01:00:00"}
  export-gt:
    params: {protocol: benchmark, dataset: synthetic, split: demo/test_files.txt}   # dense exact GT
  evaluate-depth:
    params: {protocol: eigen, untrained: true}     # Garg crop, 1e-3..80 m, median scaling
  evaluate-flow:
    params: {untrained: true, dis: medium}
  report:
    params: {title: "jdof-pipe synthetic demo"}
