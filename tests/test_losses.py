"""Loss terms against hand-computed values and an independent NumPy SSIM."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from jdof_pipe.losses import (build_region_batch, composite, disparity_smoothness, edge_aware_smoothness,
                              epe_map, flow_epe_loss, masks_from_labels, md2_reprojection_error,
                              min_reprojection_loss, multiscale_flow_loss, photometric_error, ssim,
                              sum_over_regions)


C1, C2 = 0.01 ** 2, 0.03 ** 2


def numpy_ssim(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """SSIM map of 2D images with 3x3 box statistics on reflection-padded images."""
    def box(x: np.ndarray) -> np.ndarray:
        p = np.pad(x, 1, mode="reflect")
        h, w = x.shape
        return sum(p[i:i + h, j:j + w] for i in range(3) for j in range(3)) / 9.0
    ma, mb = box(a), box(b)
    va, vb, cov = box(a * a) - ma ** 2, box(b * b) - mb ** 2, box(a * b) - ma * mb
    return (2 * ma * mb + C1) * (2 * cov + C2) / ((ma ** 2 + mb ** 2 + C1) * (va + vb + C2))


def const_ssim(x: float, y: float) -> float:
    """SSIM of two constant images: the variance terms are C2 / C2."""
    return (2 * x * y + C1) / (x * x + y * y + C1)


def test_ssim_matches_numpy_and_identity() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.uniform(size=(2, 7, 9)), rng.uniform(size=(2, 7, 9))
    out = ssim(torch.from_numpy(a)[None], torch.from_numpy(b)[None])[0].numpy()
    for c in range(2):
        assert np.allclose(out[c], numpy_ssim(a[c], b[c]), atol=1e-10)
    assert torch.allclose(ssim(torch.from_numpy(a)[None], torch.from_numpy(a)[None]), torch.ones(1, 2, 7, 9, dtype=torch.float64))


def test_photometric_error_hand_values() -> None:
    a, b = torch.full((1, 3, 5, 6), 0.2), torch.full((1, 3, 5, 6), 0.5)
    expect = 0.45 * (1 - const_ssim(0.2, 0.5)) + 0.1 * 0.3
    out = photometric_error(a, b)
    assert out.shape == (1, 1, 5, 6) and torch.allclose(out, torch.full_like(out, expect), atol=1e-6)
    assert torch.allclose(photometric_error(a, b, alpha=0.0), torch.full_like(out, 0.3))
    assert torch.equal(photometric_error(a, a), torch.zeros_like(out))


def test_md2_reprojection_error_halves_ssim() -> None:
    a, b = torch.full((1, 3, 4, 4), 0.5, dtype=torch.float64), torch.full((1, 3, 4, 4), 0.6, dtype=torch.float64)
    expect = 0.85 * (1 - const_ssim(0.5, 0.6)) / 2 + 0.15 * 0.1
    assert torch.allclose(md2_reprojection_error(a, b), torch.full((1, 1, 4, 4), expect, dtype=torch.float64))


def test_min_reprojection_and_automask() -> None:
    target = torch.full((2, 3, 6, 8), 0.5, dtype=torch.float64)
    # sample 0: the warp is exact (reprojection wins); sample 1: the scene looks static and the
    # warp is worse than the unwarped source (identity wins, auto-masked)
    warped = torch.stack([target[0], target[1] + 0.2])
    source = target + 0.1
    loss, mask = min_reprojection_loss(target, [warped, warped + 0.3], [source, source + 0.2],
                                       generator=torch.Generator().manual_seed(0))
    e01 = 0.85 * (1 - const_ssim(0.6, 0.5)) / 2 + 0.15 * 0.1
    assert abs(loss.item() - (0.0 + e01) / 2) < 1e-4
    assert mask[0].all() and not mask[1].any()
    loss2, mask2 = min_reprojection_loss(target, [warped + 0.3, warped])
    assert abs(loss2.item() - (0.0 + 0.85 * (1 - const_ssim(0.7, 0.5)) / 2 + 0.15 * 0.2) / 2) < 1e-5
    assert mask2.all()


def test_edge_aware_smoothness_hand_values() -> None:
    w = 6
    disp = (1.0 + 0.1 * torch.arange(w, dtype=torch.float64)).expand(1, 1, 4, w)
    flat = torch.full((1, 3, 4, w), 0.3, dtype=torch.float64)
    mean = disp.mean().item()
    assert abs(disparity_smoothness(disp, flat).item() - 0.1 / mean) < 1e-6
    assert abs(disparity_smoothness(3 * disp, flat).item() - 0.1 / mean) < 1e-6
    edge = flat.clone()
    edge[..., 3:] = 1.3  # a step of 1.0 between columns 2 and 3
    expect = 0.1 / mean * (4 + np.exp(-1.0)) / 5
    assert abs(disparity_smoothness(disp, edge).item() - expect) < 1e-6
    flow = torch.zeros(1, 2, 3, 3, dtype=torch.float64)
    flow[:, 1, 2, :] = 2.0  # a jump of 2 in v between rows 1 and 2, channel mean 1
    assert abs(edge_aware_smoothness(flow, torch.zeros(1, 3, 3, 3, dtype=torch.float64)).item() - 1.0 / 2) < 1e-12


def test_epe_hand_values() -> None:
    a = torch.zeros(1, 2, 2, 2)
    b = torch.zeros(1, 2, 2, 2)
    b[0, 0, 0, 0], b[0, 1, 0, 0] = 3.0, 4.0
    assert torch.allclose(epe_map(a, b)[0, 0], torch.tensor([[5.0, 0.0], [0.0, 0.0]]), atol=1e-5)
    assert abs(flow_epe_loss(a, b).item() - 5 / 4) < 1e-5
    valid = torch.tensor([[[[True, True], [False, False]]]])
    assert abs(flow_epe_loss(a, b, valid).item() - 5 / 2) < 1e-5


def test_multiscale_flow_loss_rescales_coarse_flow() -> None:
    target = torch.zeros(1, 2, 8, 16)
    target[:, 0] = 2.0
    coarse = torch.zeros(1, 2, 4, 8)
    coarse[:, 0] = 1.0  # 1 px at half resolution = 2 px at full
    assert multiscale_flow_loss([target.clone(), coarse], target).item() < 1e-5
    assert abs(multiscale_flow_loss([coarse * 2], target).item() - 2.0) < 1e-5


def test_region_batch_from_labels() -> None:
    labels = torch.tensor([[[0, 0, 1], [0, 2, 2]], [[0, 0, 0], [0, 0, 0]]])
    masks = masks_from_labels(labels)
    assert masks.shape == (2, 3, 2, 3) and torch.equal(masks.sum(1), torch.ones(2, 2, 3))
    frames = torch.rand(2, 3, 2, 3)
    rb = build_region_batch(frames, frames + 1, masks)
    assert rb.sample_index.tolist() == [0, 0, 0, 1] and rb.region_index.tolist() == [0, 1, 2, 0]
    assert torch.equal(rb.images_t[1], frames[0] * (labels[0] == 1))
    assert torch.equal(rb.images_t1[3], frames[1] + 1)
    back = composite(rb.images_t, rb.masks_t, rb.sample_index, 2)
    assert torch.allclose(back, frames)
    assert sum_over_regions(torch.tensor([1.0, 2.0, 3.0, 4.0]), rb.sample_index, 2).tolist() == [6.0, 4.0]
    full = build_region_batch(frames, frames, masks, drop_empty=False)
    assert full.images_t.shape[0] == 6
    ignore = masks_from_labels(torch.tensor([[[-1, 0]]]), num_regions=2)
    assert ignore.tolist() == [[[[0.0, 1.0]], [[0.0, 0.0]]]]


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_photometric_error_gradient_is_finite(dtype: torch.dtype) -> None:
    a = torch.rand(1, 3, 6, 6, dtype=dtype, requires_grad=True)
    photometric_error(a, a.detach()).mean().backward()
    assert torch.isfinite(a.grad).all()
