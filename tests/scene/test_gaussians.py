"""Space order of Gaussians (scar3d_core.scene.gaussians.spatial_order)."""

from __future__ import annotations

import pytest
import torch

from scar3d_core.scene.gaussians import morton_codes, morton_codes_reference, spatial_order
from tests.render.scenes import random_model


@pytest.mark.parametrize(
    "points",
    [
        torch.rand(300, 3, generator=torch.Generator().manual_seed(0)) * 7 - 2,
        torch.tensor([[0.5, -1.0, 2.0]] * 4),  # all at one point: no extent
        torch.stack([torch.linspace(0, 1, 50), torch.zeros(50), torch.linspace(3, -3, 50)], dim=1),  # flat
    ],
)
def test_morton_codes_match_the_bit_by_bit_reference(points: torch.Tensor) -> None:
    assert torch.equal(morton_codes(points), morton_codes_reference(points))


def test_morton_codes_interleave_x_y_z_from_the_lowest_bit() -> None:
    # The box's corners: (0,0,0) -> 0, x at its top -> every third bit from bit 0, and so on.
    corners = torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    codes = morton_codes(corners).tolist()
    every_third = sum(1 << (3 * b) for b in range(21))
    assert codes == [0, every_third, every_third << 1, every_third << 2]


def test_spatial_order_is_a_permutation_that_keeps_a_region_in_few_runs() -> None:
    model = random_model(3, 20_000, dtype=torch.float32)
    box = torch.tensor([6.0, 4.0, 3.0])
    model.means = torch.rand(20_000, 3, generator=torch.Generator().manual_seed(4)) * box
    ordered = spatial_order(model)
    assert torch.equal(torch.sort(morton_codes(ordered.means)).values, morton_codes(ordered.means))
    rows = lambda m: sorted(map(tuple, torch.cat([m.means, m.opacity_logits[:, None]], 1).tolist()))  # noqa: E731
    assert rows(ordered) == rows(model)
    assert torch.equal(spatial_order(ordered).means, ordered.means)  # already ordered: unchanged

    def blocks(m, size: int = 512) -> int:  # type: ignore[no-untyped-def]
        """Blocks of `size` records that hold a Gaussian of a small ball (a local change)."""
        centre, radius = torch.tensor([2.0, 2.5, 1.5]), 0.3
        inside = torch.nonzero((m.means - centre).norm(dim=1) < radius).squeeze(1)
        assert len(inside) > 10
        return len(set((inside // size).tolist()))

    assert blocks(ordered) * 4 <= blocks(model), (blocks(ordered), blocks(model))
