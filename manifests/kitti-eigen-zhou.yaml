# The paper's KITTI setup (Lu & Chen): Eigen-Zhou training split at 352x1216, the paper's widths
# (93.2 M parameters) and learning rates, min_area 3000, multi-GPU resources; Eigen test evaluation.
# Point the environment at your data (monodepth2's split files are not redistributed here):
#   export KITTI_RAW=/data/kitti_raw MONODEPTH2_SPLITS=/src/monodepth2/splits
#   jdof-pipe validate manifests/kitti-eigen-zhou.yaml && jdof-pipe submit -m manifests/kitti-eigen-zhou.yaml --scheduler slurm
name: kitti-eigen-zhou
seed: 0
datasets:
  kitti: {format: kitti_raw, root: "${KITTI_RAW}"}
splits:
  eigen_zhou_train: "${MONODEPTH2_SPLITS}/eigen_zhou/train_files.txt"
  eigen_test: "${MONODEPTH2_SPLITS}/eigen/test_files.txt"
stages:
  shard:
    params: {dataset: kitti, split: eigen_zhou_train, width: 1216, height: 352, jpeg_quality: 95, shard_size_mb: 150}
    resources: {cpus: 4, mem: 8G, time: "02:00:00", partition: cpu, max_concurrent: 64}
  flow:
    params: {source: dis, dis_preset: medium}
    resources: {cpus: 4, mem: 8G, time: "02:00:00", partition: cpu, max_concurrent: 64}
  segment:
    params: {mode: paper, min_area: 3000}
    resources: {cpus: 2, mem: 4G, time: "01:00:00", partition: cpu, max_concurrent: 64}
  train:
    params: {method: paper, bilateral: true, models: paper, epochs: 40, batch_size: 4, lr_depth: 0.001,
             lr_pose: 0.0001, lr_flow: 0.001, lr_step_epochs: 20, lr_gamma: 0.1, flow_weight: 0.1,
             refresh_every: 10, num_workers: 8}
    resources: {cpus: 32, gpus: 4, nodes: 2, mem: 256G, time: "72:00:00", partition: gpu}
  export-gt:
    params: {protocol: eigen, dataset: kitti, split: eigen_test}
    resources: {cpus: 2, mem: 8G, time: "01:00:00", partition: cpu}
  evaluate-depth:
    params: {protocol: eigen, max_depth: 80.0}
    resources: {cpus: 8, gpus: 1, mem: 32G, time: "02:00:00", partition: gpu}
  report:
    params: {title: "jdof-pipe: KITTI Eigen", flow: false}
