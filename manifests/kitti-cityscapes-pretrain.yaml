# Cityscapes pretraining at the paper's size and widths (the "K+CS" setting): Cityscapes sequences
# (hood cropped) -> DIS flow -> motion masks -> joint training. Its checkpoint initialises KITTI training.
#   export CITYSCAPES=/data/cityscapes     # holds leftImg8bit_sequence/ and camera/
#   jdof-pipe validate manifests/kitti-cityscapes-pretrain.yaml
name: kitti-cityscapes-pretrain
seed: 0
datasets:
  cityscapes: {format: cityscapes, root: "${CITYSCAPES}"}
stages:
  shard:
    params: {dataset: cityscapes, split: train, width: 1216, height: 352, stride: 1, shard_size_mb: 150}
    resources: {cpus: 4, mem: 8G, time: "02:00:00", partition: cpu, max_concurrent: 64}
  flow:
    params: {source: dis, dis_preset: medium}
    resources: {cpus: 4, mem: 8G, time: "02:00:00", partition: cpu, max_concurrent: 64}
  segment:
    params: {mode: paper, min_area: 3000}
    resources: {cpus: 2, mem: 4G, time: "01:00:00", partition: cpu, max_concurrent: 64}
  train:
    params: {method: paper, bilateral: true, models: paper, epochs: 20, batch_size: 4, lr_depth: 0.001,
             lr_pose: 0.0001, lr_flow: 0.001, lr_step_epochs: 20, lr_gamma: 0.1, flow_weight: 0.1,
             refresh_every: 10, num_workers: 8}
    resources: {cpus: 32, gpus: 4, nodes: 2, mem: 256G, time: "72:00:00", partition: gpu}
