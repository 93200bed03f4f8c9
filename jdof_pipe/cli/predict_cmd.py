"""``jdof-pipe predict``: depth and flow for images, folders or videos with a train checkpoint."""

from __future__ import annotations

import tempfile
from pathlib import Path

import click

DEFAULT_SIZE = (416, 128)


@click.command("predict")
@click.option("--checkpoint", "checkpoint", required=True, type=click.Path(path_type=Path),
              help="A train checkpoint (the train stage's checkpoint.pt), or a folder written by "
                   "`jdof-pipe export` (run with onnxruntime or TorchScript).")
@click.argument("inputs", metavar="INPUT...", nargs=-1, required=True)
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path), help="Output folder.")
@click.option("--batch-size", type=int, default=8, show_default=True, help="Frames per forward pass.")
@click.option("--device", default="auto", show_default=True, help="auto (cuda when available), cpu, cuda or cuda:N.")
@click.option("--width", type=int, default=None, help="Working width (default: the checkpoint's, else 416).")
@click.option("--height", type=int, default=None, help="Working height (default: the checkpoint's, else 128).")
@click.option("--flow/--no-flow", default=True, show_default=True, help="Also predict flow between consecutive frames.")
@click.option("--amp/--no-amp", default=True, show_default=True,
              help="bf16 autocast and channels_last on a CUDA device (ignored on the CPU).")
@click.option("--compile", "compile_", is_flag=True, help="torch.compile the nets (the first batch compiles).")
def predict(checkpoint: Path, inputs: tuple[str, ...], out: Path, batch_size: int, device: str,
            width: int | None, height: int | None, flow: bool, amp: bool, compile_: bool) -> None:
    """Predict depth (16-bit KITTI png + .npy) and flow to the next frame (KITTI flow png) for each
    frame of INPUT... (images, folders of images, or video files; paths or fsspec URLs such as
    s3://bucket/drive/, downloaded first), with a colour preview per frame.

    Each folder or video is a sequence (its own sub-folder of --out); loose images form one
    sequence in the order given. Depth from a monocular self-supervised net is relative (up to scale).
    """
    from jdof_pipe.progress import progress

    from jdof_pipe.errors import UserError
    from jdof_pipe.device import resolve_device
    from jdof_pipe.predict import DepthPredictor, FlowPredictor, load_nets
    from jdof_pipe.predict.inputs import collect_inputs
    from jdof_pipe.predict.remote_inputs import localise
    from jdof_pipe.predict.run import predict_sequences
    from jdof_pipe.speed import prepare
    from jdof_pipe.storage import is_url

    if (width is None) != (height is None):
        raise UserError("predict: give --width and --height together")
    if batch_size < 1:
        raise UserError(f"predict: --batch-size must be >= 1, got {batch_size}")
    if any(is_url(i) for i in inputs):  # object storage: read local copies (same names)
        tmp = tempfile.TemporaryDirectory(prefix="jdof-predict-")
        inputs = tuple(localise(inputs, Path(tmp.name)))
    sequences = collect_inputs(inputs)
    if checkpoint.is_dir():  # an export folder: its own working size and runtime (CPU)
        from jdof_pipe.export.runtime import load_exported

        if width is not None:
            raise UserError("predict: an export folder has its working size fixed in model.json; drop --width/--height")
        depth, flow_exported, info = load_exported(checkpoint)
        flow_fn = flow_exported if flow else None
        size, dev = depth.size, f"{info['format']} export"
    else:
        dev = resolve_device(device, where="--device")
        nets = load_nets(checkpoint, dev)
        fast = amp and dev.type == "cuda"
        for net in (nets.depth, nets.flow):
            prepare(net, dev, channels_last=fast, compile=compile_)
        size = (width, height) if width is not None and height is not None else (nets.input_size or DEFAULT_SIZE)
        depth = DepthPredictor(nets.depth, nets.config.min_depth, nets.config.max_depth, size, dev, amp=amp)
        flow_fn = FlowPredictor(nets.flow, size, dev, amp=amp) if flow else None
    total = sum(s.count for s in sequences)
    with progress(total or None, "predict", "frame") as bar:
        counts = predict_sequences(sequences, out, depth, flow_fn, batch_size, bar.update)
    click.echo(f"wrote {counts.frames} depth maps and {counts.flows} flows to {out} "
               f"(working size {size[0]}x{size[1]}, {dev})")
