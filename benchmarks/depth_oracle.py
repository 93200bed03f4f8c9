"""Does depth learn here? DepthNet training with the synthetic world's exact camera poses.

Self-supervised depth needs a DepthNet that can learn and a PoseNet that finds the ego-motion. This
script separates the two on the demo world (issue 6):

* ``oracle`` rows: only the DepthNet trains, with monodepth2's loss (minimum reprojection over
  t-1 and t+1, auto-mask, smoothness 1e-3) and the *exact* relative poses of ``gt/poses.txt``,
  their translation scaled by ``--tscale`` (self-supervised depth has no metric scale; 0.05 puts
  the scene near the untrained net's ~0.2 m depth);
* ``joint`` rows (``--joint``): DepthNet and PoseNet train together (the same loss, the PoseNet's
  poses), and each row also prints how well the PoseNet's translation points along the true one
  (mean cosine) and its rotation error. ``--flow-weight W`` adds ``W * L_flow``: the EPE between the
  flow synthesised from depth and pose and the ``flow`` stage's cached flow (DIS in the demo), as
  ``flow_target: initial`` does in the trainer.

Every ``--every`` steps it prints AbsRel / a1 (benchmark protocol, median scaling, on the world's
test split at the working size) next to the machine. With PyTorch's default conv init the oracle
stayed at AbsRel 0.68 after 100 steps (the U-Net's signal vanished; He init fixed it).

    python benchmarks/depth_oracle.py [-m manifests/synthetic-demo.yaml] [--steps 40] [--joint [--flow-weight 0.1]]
"""

from __future__ import annotations

import argparse
import json
import time
from functools import lru_cache, partial
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from _machine import cpu_model  # benchmarks/ is on sys.path when run as a script
from jdof_pipe.data.stream import TripletStream, join_npz
from jdof_pipe.geometry import flow_from_depth_pose, invert_pose, pose_vec_to_mat, warp_by_depth_pose
from jdof_pipe.losses import flow_epe_loss, md2_scale_loss
from jdof_pipe.manifest import load_manifest
from jdof_pipe.models import JointNets, ModelConfig, disp_to_depth
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.train.batch import collate, to_device
from jdof_pipe.train.evaluate import evaluate_depth, load_eval_set
from jdof_pipe.train.reader import flow_lookup


@lru_cache(maxsize=None)
def drive_poses(root: Path, drive: str) -> np.ndarray:
    """``(F-1, 3, 4)`` camera t -> t+1 of one drive (``gt/poses.txt``), read once per drive."""
    return np.loadtxt(root / drive.split("_drive_")[0] / drive / "gt/poses.txt").reshape(-1, 3, 4)


def relative_poses(root: Path, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(T t -> t+1, T t -> t-1) 4x4 of sample ``key`` (``<drive>_<frame:010d>_<side>``)."""
    drive, frame = key.rsplit("_", 2)[0], int(key.rsplit("_", 2)[1])
    rows = drive_poses(root, drive)
    full = [np.vstack([m, [0.0, 0.0, 0.0, 1.0]]) for m in (rows[frame], rows[frame - 1])]
    return full[0], np.linalg.inv(full[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-m", "--manifest", default="manifests/synthetic-demo.yaml")
    ap.add_argument("--cache-root", default=None)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--tscale", type=float, default=0.05)
    ap.add_argument("--joint", action="store_true", help="train the PoseNet too (its poses, not GT)")
    ap.add_argument("--split", default="demo/test_files.txt", help="GT split of the synth entry")
    ap.add_argument("--flow-weight", type=float, default=0.0, help="--joint: weight of L_flow against the flow "
                    "stage's cached flow (0 = photometric loss only)")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    reg = Registry.from_entry_points()
    man = load_manifest(args.manifest, reg, args.cache_root)
    use_flow = args.joint and args.flow_weight > 0
    needed = ["synth", "shard"] + (["flow"] if use_flow else [])
    run(man, reg, needed, echo=lambda _: None)
    res = resolve(man, reg, needed)
    root, shard = res["synth"].entry.path, res["shard"].entry.path
    rows = json.loads((shard / "shards.json").read_text())
    steps = [partial(join_npz, lookup=flow_lookup(res["flow"].entry), field="flow", dtype="float16",
                     trailing=(2,))] if use_flow else []
    samples = list(TripletStream([str(shard / r["path"]) for r in rows], [r["count"] for r in rows], seed=0,
                                 epoch=0, rank=0, world_size=1, policy="uneven", shuffle=False, batch_size=1,
                                 steps=steps))
    for s in samples:
        fwd, bwd = (torch.tensor(m, dtype=torch.float32) for m in relative_poses(root, s["key"]))
        fwd[:3, 3] *= args.tscale
        bwd[:3, 3] *= args.tscale
        s["T_next"], s["T_prev"] = fwd, bwd
    h, w = samples[0]["cur"].shape[-2:]
    ev = load_eval_set(root, root / "splits" / args.split, (w, h))
    torch.manual_seed(0)
    cfg = ModelConfig.from_dict("demo")
    nets = JointNets(cfg)
    params = list(nets.depth.parameters()) + (list(nets.pose.parameters()) if args.joint else [])
    opt = torch.optim.Adam(params, lr=args.lr)
    rng = np.random.default_rng(0)
    probe = samples[::7]
    print(f"machine: {cpu_model()}, torch {torch.__version__}, {torch.get_num_threads()} threads; "
          f"{len(samples)} triplets {w}x{h}, batch {args.batch}, lr {args.lr}, "
          f"{'joint (PoseNet poses)' if args.joint else f'oracle (GT poses, t x {args.tscale})'}"
          + (f", L_flow weight {args.flow_weight} against flow entry {res['flow'].entry.key}" if use_flow else ""))
    print(f"{'step':>5} {'s':>6} {'loss':>7} {'AbsRel':>7} {'a1':>6}" + ("  t-cos  rot-err°" if args.joint else ""))
    t0, loss = time.perf_counter(), float("nan")
    for step in range(args.steps + 1):
        if step % args.every == 0:
            e = evaluate_depth(nets.depth, ev, cfg.min_depth, cfg.max_depth)
            line = f"{step:5d} {time.perf_counter() - t0:6.0f} {loss:7.4f} {e['abs_rel']:7.4f} {e['a1']:6.3f}"
            if args.joint:
                with torch.no_grad():
                    b = to_device(collate(probe), torch.device("cpu"))
                    T = pose_vec_to_mat(nets.pose(torch.cat((b.cur, b.next), 1)))
                G = torch.stack([s["T_next"] for s in probe])
                cos = F.cosine_similarity(T[:, :3, 3], G[:, :3, 3], dim=1).mean()
                tr = torch.einsum("nij,nij->n", T[:, :3, :3], G[:, :3, :3])
                rot = torch.rad2deg(torch.arccos(((tr - 1) / 2).clamp(-1, 1))).mean()
                line += f"  {float(cos):5.2f}  {float(rot):7.3f}"
            print(line, flush=True)
        if step == args.steps:
            break
        batch = [samples[i] for i in rng.choice(len(samples), args.batch, replace=False)]
        b = to_device(collate(batch), torch.device("cpu"))
        if args.joint:
            poses = pose_vec_to_mat(nets.pose(torch.cat((torch.cat((b.prev, b.cur), 1), torch.cat((b.cur, b.next), 1)))))
            T_prev, T_next = invert_pose(poses[:len(batch)]), poses[len(batch):]
        else:
            T_prev, T_next = torch.stack([s["T_prev"] for s in batch]), torch.stack([s["T_next"] for s in batch])
        terms = []
        for s, disp in enumerate(nets.depth(b.cur)):
            up = F.interpolate(disp, size=(h, w), mode="bilinear", align_corners=False)
            _, depth = disp_to_depth(up, cfg.min_depth, cfg.max_depth)
            warped = [warp_by_depth_pose(src, depth, T, b.K)[0] for src, T in ((b.prev, T_prev), (b.next, T_next))]
            image = F.interpolate(b.cur, size=disp.shape[-2:], mode="area")
            term = md2_scale_loss(b.cur, warped, [b.prev, b.next], disp, image, s, 1e-3)
            if use_flow:
                assert b.flow is not None
                term = term + args.flow_weight * flow_epe_loss(flow_from_depth_pose(depth, T_next, b.K), b.flow)
            terms.append(term)
        total = torch.stack(terms).mean()
        opt.zero_grad()
        total.backward()
        opt.step()
        loss = float(total.detach())


if __name__ == "__main__":
    main()
