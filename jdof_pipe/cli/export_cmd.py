"""``jdof-pipe export``: a train checkpoint's DepthNet and FlowNet as ONNX or TorchScript."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("export")
@click.option("--checkpoint", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="A train checkpoint (the train stage's checkpoint.pt).")
@click.option("--format", "fmt", type=click.Choice(["onnx", "torchscript"]), default="onnx", show_default=True,
              help="onnx (opset 18, needs `pip install jdof-pipe[onnx]`) or torchscript (traced).")
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path), help="Output folder.")
@click.option("--width", type=int, default=None, help="Working width (default: the checkpoint's, else 416).")
@click.option("--height", type=int, default=None, help="Working height (default: the checkpoint's, else 128).")
def export(checkpoint: Path, fmt: str, out: Path, width: int | None, height: int | None) -> None:
    """Write depthnet.onnx|.pt (image -> disparity), flownet.onnx|.pt (two frames -> flow), both with a
    dynamic batch axis and the input normalisation inside, and model.json (input size, layout,
    normalisation, depth range). `jdof-pipe predict --checkpoint OUT` runs them."""
    from jdof_pipe.errors import UserError
    from jdof_pipe.export.write import export_checkpoint

    if (width is None) != (height is None):
        raise UserError("export: give --width and --height together")
    size = (width, height) if width is not None and height is not None else None
    info = export_checkpoint(checkpoint, out, fmt, size)
    w, h = info["input_size"]
    click.echo(f"wrote {out}/{info['depthnet']['file']}, {out}/{info['flownet']['file']} and model.json "
               f"({fmt}{', opset ' + str(info['opset']) if info['opset'] else ''}, input {w}x{h})")
