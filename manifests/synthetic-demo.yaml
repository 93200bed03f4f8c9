# The demo: a synthetic KITTI-format world with exact ground truth, built and used end to end on a CPU.
#   jdof-pipe run all -m manifests/synthetic-demo.yaml      (or: make demo)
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
    params: {source: dis, dis_preset: medium}
    resources: {cpus: 1, mem: 2G, time: "00:20:00"}
  segment:
    params: {mode: paper, min_area: 3000}
    resources: {cpus: 1, mem: 2G, time: "00:20:00"}
