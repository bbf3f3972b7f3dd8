import pytest
import torch

from scar3d_core.render import RasterConfig, rasterize
from scar3d_core.render.reference import rasterize_reference
from scar3d_core.scene import GaussianModel
from tests.render.scenes import camera, random_model

SEEDS = [0, 1, 2, 3]


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_forward_matches_reference(seed: int, dtype: torch.dtype) -> None:
    model = random_model(seed, sh_degree=seed % 4, dtype=dtype)
    cam = camera(dtype=dtype)
    bg = torch.tensor([0.1, 0.6, 0.3], dtype=dtype)
    fast = rasterize(model, cam, background=bg)
    ref = rasterize_reference(model, cam, background=bg)
    assert fast.color.shape == (cam.height, cam.width, 3)
    for key in ("color", "depth", "alpha"):
        diff = (getattr(fast, key) - ref[key]).abs().max().item()
        assert diff < 1e-4, f"{key} differs by {diff}"
    assert torch.equal(fast.visible, ref["visible"])
    # The scene must actually exercise the renderer: some coverage, some culled Gaussians.
    assert fast.alpha.max() > 0.5
    assert (fast.radii == 0).any() and (fast.radii > 0).any()


@pytest.mark.parametrize("seed", SEEDS)
def test_gradients_match_reference(seed: int) -> None:
    dtype = torch.float64
    cam = camera(dtype=dtype)
    gen = torch.Generator().manual_seed(100 + seed)
    w_color = torch.randn(cam.height, cam.width, 3, generator=gen, dtype=dtype)
    w_depth = torch.randn(cam.height, cam.width, generator=gen, dtype=dtype)
    w_alpha = torch.randn(cam.height, cam.width, generator=gen, dtype=dtype)
    bg = torch.tensor([0.3, 0.2, 0.9], dtype=dtype)

    def grads(render_fn) -> dict[str, torch.Tensor]:  # type: ignore[no-untyped-def]
        model = random_model(seed, sh_degree=3, dtype=dtype).requires_grad_()
        pose = cam.cam_from_world.clone().requires_grad_()
        out = render_fn(model, cam.with_pose(pose), bg)
        color, depth, alpha = (
            out[k] if isinstance(out, dict) else getattr(out, k) for k in ("color", "depth", "alpha")
        )
        loss = (color * w_color).sum() + (depth * w_depth).sum() + (alpha * w_alpha).sum()
        params = {**model.parameters(), "cam_from_world": pose}
        return dict(zip(params, torch.autograd.grad(loss, list(params.values())), strict=True))

    fast = grads(rasterize)
    ref = grads(rasterize_reference)
    for name in ref:
        scale = ref[name].abs().max().item()
        assert scale > 0, f"reference gradient of {name} is zero: the test scene is too easy"
        err = (fast[name] - ref[name]).abs().max().item() / scale
        assert err < 1e-3, f"gradient of {name}: relative error {err}"


def test_gradcheck_reference_and_fast_path() -> None:
    dtype = torch.float64
    cam = camera(12, 10, dtype=dtype)
    base = random_model(7, n=8, sh_degree=1, dtype=dtype)
    base.means[:, 1] = base.means[:, 1].clamp(-1.0, 1.0)  # all in front of the camera
    base.log_scales.add_(1.0)  # big enough to cover the small image

    for fn in (rasterize_reference, rasterize):

        def render(means, quats, log_scales, logits, sh, fn=fn):  # type: ignore[no-untyped-def]
            out = fn(GaussianModel(means, quats, log_scales, logits, sh), cam)
            get = (lambda k: out[k]) if isinstance(out, dict) else (lambda k: getattr(out, k))
            return get("color"), get("depth"), get("alpha")

        inputs = tuple(t.clone().requires_grad_() for t in base.parameters().values())
        assert torch.autograd.gradcheck(render, inputs, eps=1e-6, atol=1e-5, rtol=1e-3)


def test_background_and_empty_scene() -> None:
    dtype = torch.float64
    cam = camera(dtype=dtype)
    model = random_model(0, dtype=dtype)
    model.means[:, 1] = -10.0  # everything behind the camera
    bg = torch.tensor([0.25, 0.5, 0.75], dtype=dtype)
    out = rasterize(model, cam, background=bg)
    assert torch.allclose(out.color, bg.expand_as(out.color))
    assert out.alpha.abs().max() == 0 and out.depth.abs().max() == 0
    assert not out.visible.any() and (out.radii == 0).all()


def test_alpha_is_clamped_and_transmittance_stops() -> None:
    dtype = torch.float64
    cam = camera(dtype=dtype)
    n = 30
    # A stack of nearly opaque, large Gaussians on the optical axis, front to back.
    means = torch.zeros(n, 3, dtype=dtype)
    means[:, 1] = torch.linspace(-1.0, 1.0, n, dtype=dtype)
    model = GaussianModel(
        means,
        torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=dtype).repeat(n, 1),
        torch.full((n, 3), -0.5, dtype=dtype),
        torch.full((n,), 12.0, dtype=dtype),
        torch.rand(n, 1, 3, dtype=dtype),
    )
    out = rasterize(model, cam)
    ref = rasterize_reference(model, cam)
    assert (out.color - ref["color"]).abs().max() < 1e-6
    # One splat alone is clamped at 0.99; the stack stops before transmittance drops below 1e-4.
    single = rasterize(model.subset(torch.tensor([0])), cam)
    assert single.alpha.max().item() == pytest.approx(0.99)
    assert out.alpha.max().item() == pytest.approx(1.0 - 0.01**2)
    # Only the first two splats on the axis contribute there; the back ones are still visible at the rim.
    assert out.visible[:2].all()


def test_deterministic() -> None:
    model = random_model(3, dtype=torch.float32).requires_grad_()
    cam = camera(dtype=torch.float32)
    runs = []
    for _ in range(2):
        out = rasterize(model, cam)
        (g,) = torch.autograd.grad(out.color.sum() + out.depth.sum(), [model.means])
        runs.append((out.color.detach(), g))
    assert torch.equal(runs[0][0], runs[1][0]) and torch.equal(runs[0][1], runs[1][1])


def test_means2d_gradient_for_densification() -> None:
    model = random_model(1, dtype=torch.float32).requires_grad_()
    out = rasterize(model, camera(dtype=torch.float32))
    out.means2d.retain_grad()
    out.color.sum().backward()
    assert out.means2d.grad is not None
    assert out.means2d.grad[out.visible].abs().sum() > 0
    assert out.means2d.grad[~out.visible].abs().sum() == 0


def test_bad_backend_is_a_clear_error() -> None:
    from scar3d_core.errors import BackendUnavailableError

    with pytest.raises(BackendUnavailableError, match="CUDA"):
        rasterize(random_model(0), camera(), config=RasterConfig(backend="gsplat"))
    with pytest.raises(ValueError, match="unknown render backend"):
        rasterize(random_model(0), camera(), config=RasterConfig(backend="metal"))


def test_median_depth_ignores_a_faint_splat_in_front() -> None:
    """Expected depth is pulled towards a faint floater; the depth at transmittance 0.5 is not."""
    dtype = torch.float64
    cam = camera(dtype=dtype)
    eye = cam.center
    ahead = -eye / eye.norm()  # the camera looks at the origin
    means = torch.stack([eye + 1.5 * ahead, torch.zeros(3, dtype=dtype)])  # a floater, then the surface
    logit = lambda p: float(torch.logit(torch.tensor(p)))  # noqa: E731
    model = GaussianModel(
        means,
        torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=dtype).repeat(2, 1),
        torch.full((2, 3), 1.0, dtype=dtype),  # wide: both cover the whole image
        torch.tensor([logit(0.3), logit(0.98)], dtype=dtype),
        torch.rand(2, 1, 3, dtype=dtype),
    )
    out = rasterize(model, cam)
    assert out.median_depth is not None
    v, u = int(cam.cy), int(cam.cx)
    surface = float(eye.norm())  # depth of the origin along the optical axis
    assert out.median_depth[v, u].item() == pytest.approx(surface, rel=0.02)
    assert out.depth[v, u].item() < surface - 0.3  # the floater pulls the expected depth forward
    floater_only = rasterize(model.subset(torch.tensor([0])), cam)
    assert floater_only.median_depth is not None and float(floater_only.median_depth.abs().max()) == 0.0
