"""Pixel refinement of the change masks (`detect/refine.py`)."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from scar3d_core.detect.refine import RefineConfig, differing_pixels, differing_pixels_reference


@pytest.mark.parametrize("blur", [0, 1, 2])
def test_differing_pixels_matches_its_pixel_by_pixel_reference(blur: int) -> None:
    gen = torch.Generator().manual_seed(blur)
    photo = 0.3 + 0.5 * torch.rand(9, 11, 3, generator=gen)
    render = (photo + 0.05 * torch.rand(9, 11, 3, generator=gen)).clamp(0, 1)
    render[2:5, 3:7] = torch.rand(3, 4, 3, generator=gen)
    cfg = RefineConfig(blur=blur, chroma=0.08, error=0.12)
    fast = differing_pixels(photo, render, cfg)
    assert torch.equal(fast, differing_pixels_reference(photo, render, cfg))
    assert 0 < int(fast.sum()) < fast.numel()  # the thresholds split this pair
    outside = torch.ones(9, 11, dtype=torch.bool)
    outside[2:5, 3:7] = False
    dimmer = photo * torch.tensor([0.7, 0.8, 0.9])  # another light
    cfg = RefineConfig(blur=blur, chroma=0.08, error=0.12, min_gain_pixels=10)
    gained = differing_pixels(dimmer, render, cfg, outside)
    assert torch.equal(gained, differing_pixels_reference(dimmer, render, cfg, outside))
    assert 0 < int(gained.sum()) < gained.numel()


def test_refinement_keeps_the_object_and_drops_the_margin_and_a_shadow() -> None:
    """A red cube removed from a grey floor: the render shows it, the photo the floor. The mask runs
    3 px past the cube and over its shadow (the render darker, same grey): both go; the cube
    stays. A grey cube on the grey floor (no chromaticity) stays through the colour test."""
    h = w = 30
    floor = torch.full((h, w, 3), 0.5)
    render = floor.clone()
    render[10:20, 10:20] = torch.tensor([0.8, 0.1, 0.1])  # the red cube, gone from the photo
    render[20:24, 8:20] = 0.35  # its shadow
    render[2:7, 22:27] = 0.9  # a light grey cube on the floor, gone too
    mask = torch.zeros(h, w, dtype=torch.bool)
    mask[7:26, 7:23] = True
    mask[0:9, 20:29] = True
    kept = differing_pixels(floor, render, RefineConfig(enabled=True)) & mask
    assert bool(kept[11:19, 11:19].all())  # the red cube's inside
    assert not bool(kept[21:26, 7:23].any())  # the shadow and the margin below
    assert not bool(kept[7:9, 7:23].any())  # the margin above
    assert bool(kept[3:6, 23:26].all())  # the grey cube, by its colour error
    no_colour = differing_pixels(floor, render, replace(RefineConfig(), error=1.0)) & mask
    assert not bool(no_colour[3:6, 23:26].any())  # chromaticity alone cannot see it


def test_the_channel_gain_takes_a_change_of_light_out_of_the_test() -> None:
    """The photo taken under a warmer, dimmer light than the baseline: without the gain every pixel
    differs in chromaticity; with the gain fitted outside the mask only the removed cube does."""
    h = w = 30
    gen = torch.Generator().manual_seed(0)
    floor = 0.4 + 0.2 * torch.rand(h, w, 3, generator=gen)
    render = floor.clone()
    render[10:20, 10:20] = torch.tensor([0.2, 0.6, 0.2])  # a green cube, gone from the photo
    photo = floor * torch.tensor([0.9, 0.7, 0.5])
    mask = torch.zeros(h, w, dtype=torch.bool)
    mask[7:23, 7:23] = True
    cfg = RefineConfig(enabled=True)
    assert bool(differing_pixels(photo, render, replace(cfg, match_gain=False), ~mask)[mask].all())
    kept = differing_pixels(photo, render, cfg, ~mask) & mask
    assert bool(kept[11:19, 11:19].all()) and not bool(kept[7:9, 7:23].any())
    few = replace(cfg, min_gain_pixels=h * w)  # too few pixels outside: compared as they are
    assert torch.equal(differing_pixels(photo, render, few, ~mask), differing_pixels(photo, render, few))
