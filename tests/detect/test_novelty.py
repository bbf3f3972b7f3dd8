"""Colour novelty (`DifferenceConfig.novelty_radius`): a colour the render shows nowhere near."""

import numpy as np
import torch

from scar3d_core.detect.difference import DifferenceConfig, novelty_map, novelty_mask
from scar3d_core.imageops import gaussian_blur


def _novelty_slow(render: np.ndarray, photo: np.ndarray, radius: int) -> np.ndarray:
    """The definition, pixel by pixel (no photo blur): min over the disc of the colour distance."""
    h, w, _ = photo.shape
    out = np.zeros((h, w))
    for y in range(h):
        for x in range(w):
            best = np.inf
            for dy in range(-radius, radius + 1):
                for dx in range(-radius, radius + 1):
                    if dy * dy + dx * dx > radius * radius:
                        continue
                    yy, xx = min(max(y + dy, 0), h - 1), min(max(x + dx, 0), w - 1)
                    best = min(best, float(np.linalg.norm(photo[y, x] - render[yy, xx])))
            out[y, x] = best
    return out


def test_novelty_map_matches_the_slow_definition() -> None:
    g = torch.Generator().manual_seed(0)
    render = torch.rand(11, 13, 3, generator=g)
    photo = torch.rand(11, 13, 3, generator=g)
    fast = novelty_map(render, photo, radius=3, sigma=0.0)
    slow = _novelty_slow(render.numpy().astype(np.float64), photo.numpy().astype(np.float64), 3)
    assert fast.shape == (11, 13)
    np.testing.assert_allclose(fast.numpy(), slow, atol=1e-5)


def _textured_pair() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A sharp grey texture (8-px cells) as the photo, its blurred and shifted copy as the render,
    and a purple disc (not in the render) pasted into the photo: (render, photo, disc mask)."""
    g = torch.Generator().manual_seed(1)
    h, w = 96, 128
    grey = (torch.rand(h // 8 + 2, w // 8 + 2, generator=g) > 0.5).float()
    texture = (grey.repeat_interleave(8, 0).repeat_interleave(8, 1) * 0.6 + 0.2)[..., None].expand(-1, -1, 3)
    photo = texture[4 : 4 + h, 4 : 4 + w].clone()
    blurred = gaussian_blur(texture.permute(2, 0, 1).contiguous(), 1.5).permute(1, 2, 0)
    render = blurred[5 : 5 + h, 6 : 6 + w]  # blurred and 1-2 px off, as a soft, slightly misregistered render
    yy, xx = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    disc = (yy - 50) ** 2 + (xx - 70) ** 2 <= 8**2
    photo[disc] = torch.tensor([0.55, 0.1, 0.7])
    return render, photo, disc


def _near(mask: torch.Tensor, pixels: int) -> torch.Tensor:
    """The mask grown by `pixels` (the photo's blur mixes the disc's colour into its rim)."""
    grown = torch.nn.functional.max_pool2d(mask[None, None].float(), 2 * pixels + 1, 1, pixels)
    return grown[0, 0] > 0


def test_novelty_mask_finds_a_new_colour_and_not_a_blurred_texture() -> None:
    render, photo, disc = _textured_pair()
    mask = novelty_mask(render, photo, DifferenceConfig(novelty_radius=6))
    assert mask.shape == disc.shape
    inside = float(mask[disc].float().mean())
    outside = float(mask[~_near(disc, 2)].float().mean())
    assert inside > 0.9, inside
    assert outside < 0.01, outside
    # The plain colour difference of the same pair flags the blurred texture's edges too.
    assert float(((render - photo).norm(dim=-1) > 0.2)[~disc].float().mean()) > 0.1


def test_novelty_radius_zero_turns_it_off() -> None:
    render, photo, disc = _textured_pair()
    assert DifferenceConfig().novelty_radius > 0  # on by default (docs/detection.md)
    assert novelty_mask(render, photo, DifferenceConfig()).any()
    assert not novelty_mask(render, photo, DifferenceConfig(novelty_radius=0)).any()


def test_a_shrunk_novelty_search_still_finds_the_new_colour() -> None:
    render, photo, disc = _textured_pair()
    full = novelty_map(render, photo, 6, 0.5)
    shrunk = novelty_map(render, photo, 6, 0.5, scale=2)
    assert shrunk.shape == full.shape
    inner = disc & ~_near(~disc, 3)  # away from the disc's rim, which the shrinking blurs
    assert float(shrunk[inner].min()) > 0.3
    assert float(shrunk[~_near(disc, 4)].quantile(0.99)) < 0.2
