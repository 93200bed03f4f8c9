# The demo: a synthetic KITTI-format world with exact ground truth, built and used end to end on a CPU.
#   jdof-pipe run all -m manifests/synthetic-demo.yaml      (or: make demo)
name: synthetic-demo
seed: 0
deterministic: true
datasets:
  synthetic: {format: synth}            # the synth stage's entry is a KITTI raw root
stages:
  synth:
    params: {width: 416, height: 128, drives: 4, frames_per_drive: 24, test_drives: 1, flow2015_pairs: 10}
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
