# Cityscapes pretraining at the paper's size and widths (the "K+CS" setting): Cityscapes sequences
# (hood cropped) -> DIS flow -> motion masks -> joint training. Its checkpoint initialises KITTI training.
#   export CITYSCAPES=/data/cityscapes     # holds leftImg8bit_sequence/ and camera/
#   jdof-pipe validate manifests/kitti-cityscapes-pretrain.yaml
# Chaining to KITTI (one manifest per dataset): run this manifest's train to completion; its checkpoint is
# <cache>/train/<key>/checkpoint.pt (`jdof-pipe plan -m manifests/kitti-cityscapes-pretrain.yaml --json`
# gives the train entry's path). Then start the KITTI run from those weights by adding to the train params
# of manifests/kitti-eigen-zhou.yaml
#   init_checkpoint: "${CS_PRETRAIN}"      # export CS_PRETRAIN=<that entry>/checkpoint.pt
# (fresh optimisers, schedulers and epoch 0; the KITTI train key hashes the file's bytes).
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
