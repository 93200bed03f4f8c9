# The demo: a synthetic KITTI-format world with exact ground truth, run end to end on a CPU in a few
# minutes: synth -> shard -> flow (DIS) -> segment, flow-pretrain (FlowNet distilled from DIS) ->
# train (the paper's method) and train-baseline (monodepth2, same budget, same shards) -> export-gt ->
# evaluate-depth (trained, monodepth2, untrained, constant on 112 frames of 8 held-out drives) /
# evaluate-flow (with the untrained nets and DIS side by side) -> report. Experiments behind the
# settings: docs/EXPERIMENTS.md.
#   make demo      (= jdof-pipe run all -m manifests/synthetic-demo.yaml && jdof-pipe results -m ...)
name: synthetic-demo
seed: 0
deterministic: true
datasets:
  synthetic: {format: synth}            # the synth stage's entry is a KITTI raw root
stages:
  synth:
    # 14 short drives with oncoming, crossing (intersection 12-22 m beyond the last position) and lead
    # traffic at city speeds; the last 8 are the test split (112 frames; moving objects are 15.7 % of
    # their GT pixels)
    params: {width: 416, height: 128, drives: 14, frames_per_drive: 16, test_drives: 8, flow2015_pairs: 10,
             ego_speed: [4.0, 8.0], oncoming_cars: 3, lead_cars: 1, crossing_cars: 2, crossing_ahead: [12.0, 22.0]}
    resources: {cpus: 1, mem: 2G, time: "00:20:00"}
  shard:
    # training at 208x64 (the world is rendered at 416x128; evaluation is at the GT's 416x128): a step
    # of the demo nets costs ~8x less than at 416x128, so the same minutes buy the ~300 steps depth
    # needs before it learns (docs/EXPERIMENTS.md)
    params: {dataset: synthetic, split: demo/train_files.txt, width: 208, height: 64, samples_per_shard: 16}
    resources: {cpus: 1, mem: 2G, time: "00:20:00"}
  flow:
    # DIS medium, tracked down to full resolution with 4 px patches at every pixel, no patch mean
    # normalisation (constant lighting here) and a lighter refinement smoothness (benchmarks/segment_iou.py)
    # backward: the flow t -> t-1 too, for contact mode's check of a point beyond the ground
    params: {source: dis, dis_preset: medium, dis_finest_scale: 0, dis_patch_size: 4, dis_patch_stride: 1,
             dis_mean_normalization: false, dis_refine_alpha: 10.0, backward: true}
    resources: {cpus: 1, mem: 2G, time: "00:20:00"}
  segment:
    # the cold start: the paper's edge method on the DIS flow, kept where the flow, read as a static
    # point under the fitted ego-motion, floats above the ground or sinks below it in t+1 and t-1
    # (mode contact: recall 0.53, precision 0.77 of the moving objects with >= 4 px own motion;
    # summary.json quality, jdof-pipe results). unconfirmed: ignore puts the paper regions it drops
    # in no region (5.4 % of the pixels here, 18 % on KITTI 0013: static objects at depth edges,
    # where DIS errs most), so training fits neither a pose nor the flow there. Against the paper's
    # regions as they are (mode paper): static AbsRel 0.015 better, moving objects 0.038 worse over
    # three seeds, and no dynamic region on KITTI 0013's static left side instead of 12
    # (docs/EXPERIMENTS.md).
    # rigid_px / rigid_ratio: the thresholds of train's rigid refresh (used, and keyed, in mode rigid
    # only; they key the train entry through its refresh)
    params: {mode: contact, unconfirmed: ignore, min_area: 3000, rigid_px: 26.4, rigid_ratio: 0.7}
    resources: {cpus: 1, mem: 2G, time: "00:20:00"}
  flow-pretrain:
    # the FlowNet's cold start for train (flownet_init: pretrain): 300 steps regressing the DIS flow
    params: {objective: distill, models: demo, epochs: 100, max_steps: 300, batch_size: 4, lr: 0.001,
             device: cpu}
    resources: {cpus: 2, gpus: 0, mem: 4G, time: "00:20:00"}
  train:
    # the paper's method at demo widths, 16 epochs of 21 steps (84 training samples, batch 4). Measured
    # choices (docs/EXPERIMENTS.md): automask (without it cars that move with the camera train to
    # infinite depth and moving-object AbsRel diverges), the DepthNet on the full frame with the
    # dynamic regions training the PoseNet only (depth_input full, dynamic_depth false), smoothness,
    # at most 3 dynamic regions per sample, an EMA of the weights (the raw ones swing by 0.1-0.2 AbsRel
    # between evaluations 50 steps apart) and a cosine lr. L_flow against the cached DIS flow
    # (flow_target initial) and the distilled FlowNet are the cold start; lambda 0.3 (L_flow is in pixels
    # of the 208x64 training size, ~6x smaller than at the paper's 1216x352): at the paper's 0.1 one
    # training seed in three collapsed to a constant depth. One mask refresh, before epoch 12: DIS
    # against the rigid flow of the EMA DepthNet + PoseNet (refresh_mode rigid, refresh_flow dis), a
    # pixel whose rigid flow or flow leaves the image tested against t-1 (refresh_backward): recall
    # 0.72-0.73, precision 0.71-0.73 for the 3 largest regions (seeds 0-2), depth equal within the
    # noise over three seeds.
    # Earlier refreshes hurt: at epoch 8 the younger nets' masks (0.76 / 0.50) made moving-object depth
    # worse on each of three seeds (docs/EXPERIMENTS.md). 16 epochs, not 12, since
    # the step became 1.4x faster: all and static AbsRel better on each of three seeds. flow_automask
    # 0.02: L_flow also leaves out what the warp explains worse than no warp (a car ahead moving with
    # the camera, which it otherwise drags towards infinite depth): moving-object AbsRel lower on each
    # of three seeds.
    params: {method: paper, models: demo, epochs: 16, max_steps_per_epoch: null, batch_size: 4, lr_depth: 0.001,
             lr_pose: 0.001, lr_flow: 0.001, lr_schedule: cosine, ema_decay: 0.99, refresh_every: 12,
             refresh_mode: rigid, refresh_flow: dis, refresh_backward: true,
             num_workers: 1, checkpoint_every: 0, max_regions: 3, flow_target: initial, flownet_init: pretrain,
             depth_hold_steps: 10, automask: true, flow_automask: 0.02, depth_input: full, dynamic_depth: false,
             smoothness_weight: 0.001, flow_weight: 0.3}
    resources: {cpus: 2, gpus: 0, mem: 8G, time: "01:00:00"}
  train-baseline:
    # monodepth2 with train's params (epochs, steps, batch, lr, EMA, widths, seed offset): the
    # reference the paper's method must beat on moving objects
    resources: {cpus: 2, gpus: 0, mem: 8G, time: "01:00:00"}
  export-gt:
    params: {protocol: benchmark, dataset: synthetic, split: demo/test_files.txt}   # dense exact GT
  evaluate-depth:
    params: {protocol: eigen, untrained: true}     # Garg crop, 1e-3..80 m, median scaling
  evaluate-flow:
    params: {untrained: true, dis: medium}
  report:
    params: {title: "jdof-pipe synthetic demo"}
