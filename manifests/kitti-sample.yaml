# The real KITTI raw sample (drive 0013, frames 0-4) from $JDOF_REAL_DATA: shard -> DIS flow -> segment.
#   JDOF_REAL_DATA=../shared/real-data jdof-pipe run segment -m manifests/kitti-sample.yaml
#   jdof-pipe cache show-sample 2011_09_26_drive_0013_sync_0000000002_l -m manifests/kitti-sample.yaml --out s.png
name: kitti-sample
seed: 0
deterministic: true
datasets:
  kitti: {format: kitti_raw, root: "${JDOF_REAL_DATA}/kitti_raw"}
splits:
  sample: splits/kitti-0013-sample.txt
stages:
  shard:
    params: {dataset: kitti, split: sample, width: 1216, height: 352, samples_per_shard: 8}
  flow:
    params: {source: dis, dis_preset: medium, backward: true}   # the flow t -> t-1 too, for contact mode
  segment:
    # as the demo's cold start: paper regions off the ground (a sink must sink in t-1 too); the paper
    # regions that stay on it are in no region (label 255), left out of training
    params: {mode: contact, min_area: 3000, unconfirmed: ignore}
