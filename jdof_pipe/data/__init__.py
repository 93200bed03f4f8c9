"""Dataset formats (KITTI, Cityscapes, the synthetic world), triplet shards and the streaming reader."""
