import pytest
import torch

from scar3d_core.render import trace
from scar3d_core.render.reference import trace_reference
from tests.render.scenes import camera, random_model


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_trace_matches_reference(seed: int, dtype: torch.dtype) -> None:
    model = random_model(seed, dtype=dtype)
    cam = camera(dtype=dtype)
    mask = torch.rand(cam.height, cam.width, generator=torch.Generator().manual_seed(seed)) > 0.4
    fast = trace(model, cam, mask)
    ref = trace_reference(model, cam, mask)
    assert fast.weights.shape == (len(model),)
    scale = ref["weights"].abs().max()
    assert scale > 0
    rel = ((fast.weights - ref["weights"]).abs() / ref["weights"].abs().clamp_min(1e-3 * scale)).max()
    assert rel < 1e-5
    assert torch.equal(fast.n_pixels, ref["n_pixels"])
    assert torch.equal(fast.n_in_mask, ref["n_in_mask"])
    assert torch.equal(fast.visible, fast.n_pixels > 0)


def test_full_mask_weights_sum_to_rendered_alpha() -> None:
    model = random_model(4)
    cam = camera()
    out = trace(model, cam, torch.ones(cam.height, cam.width, dtype=torch.bool))
    assert out.weights.sum().item() == pytest.approx(out.render.alpha.sum().item(), rel=1e-10)
    assert torch.equal(out.n_in_mask, out.n_pixels)


def test_stacked_masks_equal_separate_traces() -> None:
    model = random_model(5)
    cam = camera()
    gen = torch.Generator().manual_seed(0)
    masks = torch.rand(2, cam.height, cam.width, generator=gen)  # soft masks are allowed
    both = trace(model, cam, masks)
    assert both.weights.shape == (len(model), 2)
    for k in range(2):
        one = trace(model, cam, masks[k])
        assert torch.allclose(both.weights[:, k], one.weights)
        assert torch.equal(both.n_in_mask[:, k], one.n_in_mask)


def test_center_pixel_and_depth() -> None:
    model = random_model(6)
    cam = camera()
    out = trace(model, cam, torch.zeros(cam.height, cam.width))
    uv, z = cam.project(model.means)
    inside = (z > 0.01) & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
    on = out.center_pixel[:, 0] >= 0
    assert on.sum() > 10
    assert torch.equal(on, inside & (out.render.radii > 0))
    px = out.center_pixel[on]
    assert torch.equal(px, torch.floor(uv[on]).long())
    assert torch.allclose(out.center_depth[on], out.render.depth[px[:, 1], px[:, 0]])
    assert torch.isnan(out.center_depth[~on]).all()
    assert torch.allclose(out.depth, z)


def test_trace_rejects_wrong_mask_shape() -> None:
    with pytest.raises(AssertionError, match="mask must be"):
        trace(random_model(0), camera(), torch.ones(5, 5))
