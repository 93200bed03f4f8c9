"""The GPU path's switches (issue 23 item 2) and its benchmark: autocast only on CUDA, channels_last
and compile applied in place (parameter names kept), and benchmarks/gpu.py running on the CPU at a
tiny size (the GPU figures come from a lent device; see docs/PERFORMANCE.md)."""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import warnings
from pathlib import Path

import torch

from jdof_pipe.models import FlowNet
from jdof_pipe.speed import autocast_for, frames_in, prepare
from tests.helpers import ROOT, cli_env


def test_autocast_is_bf16_on_cuda_only() -> None:
    assert autocast_for(torch.device("cpu"), True) is contextlib.nullcontext
    with warnings.catch_warnings():  # "CUDA is not available": the context is still built
        warnings.simplefilter("ignore")
        ctx = autocast_for(torch.device("cuda"), True)()
    assert isinstance(ctx, torch.autocast) and ctx.fast_dtype == torch.bfloat16
    assert autocast_for(torch.device("cuda"), False) is contextlib.nullcontext


def test_prepare_keeps_names_and_outputs(monkeypatch) -> None:
    torch.manual_seed(0)
    net = FlowNet([3, 4, 4, 4, 4], 4)
    names = list(net.state_dict())
    x = torch.rand(2, 6, 32, 64)
    ref = net(x)[0].detach()
    compiled = []
    monkeypatch.setattr(torch.nn.Module, "compile", lambda self, *a, **k: compiled.append(self))
    out = prepare(net, torch.device("cpu"), channels_last=True, compile=True)
    assert out is net and compiled == [net] and list(net.state_dict()) == names
    conv = next(m for m in net.modules() if isinstance(m, torch.nn.Conv2d))
    assert conv.weight.is_contiguous(memory_format=torch.channels_last)
    got = net(frames_in(x, True))[0].detach()
    assert torch.allclose(got, ref, atol=1e-5)


def test_gpu_benchmark_runs_tiny_on_the_cpu(tmp_path: Path) -> None:
    out = tmp_path / "gpu.json"
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks/gpu.py"), "--tiny", "--device", "cpu",
                          "--json", str(out)], env=cli_env(), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    fig = json.loads(out.read_text())
    assert fig["size"] == [32, 96] and fig["models"] == "demo" and fig["amp"] is False
    assert fig["inference_ms_per_frame"] > 0 and fig["step_ms_per_sample"] > 0 and fig["peak_memory_gb"] > 0
    assert 0 <= fig["data_wait_share"] < 1
    assert "inference DepthNet + FlowNet (ms/frame)" in res.stdout and "machine:" in res.stdout
