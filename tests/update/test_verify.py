"""Photometric evidence: the update changes only the detected pixels the photos show changed."""

from dataclasses import replace

import torch

from scar3d_core.detect.components import dilate
from scar3d_core.render import rasterize, trace
from scar3d_core.update import UpdateConfig, UpdateView, update_scene
from scar3d_core.update.verify import VerifyConfig, evidence_mask, verify
from tests.detect.test_detect import _scene_with_object, _views
from tests.update.test_update import removal_case

FAST = UpdateConfig(iterations=60)


def _box(h: int, w: int, y0: int, y1: int, x0: int, x1: int) -> torch.Tensor:
    m = torch.zeros(h, w, dtype=torch.bool)
    m[y0:y1, x0:x1] = True
    return m


def test_evidence_keeps_the_changed_patch_and_drops_a_false_mask_and_the_margin() -> None:
    g = torch.Generator().manual_seed(0)
    render = 0.4 + 0.1 * torch.rand(80, 120, 3, generator=g)  # texture: errors of ~0.05 everywhere
    photo = (render + 0.05 * (torch.rand(80, 120, 3, generator=g) - 0.5)).clamp(0, 1)
    patch = _box(80, 120, 20, 40, 20, 40)
    photo[patch] = torch.tensor([0.9, 0.1, 0.1])
    oversized = _box(80, 120, 10, 50, 10, 50)  # the patch with a 10-pixel margin
    false = _box(80, 120, 30, 60, 70, 100)  # nothing changed there
    cfg = VerifyConfig()
    out = evidence_mask(render, photo, oversized | false, cfg)
    assert bool(out[patch].float().mean() > 0.98)
    assert not bool(out[false].any())
    reach = cfg.blur + cfg.grow + 1  # the error blur and the grown edge, one pixel of rounding
    margin = oversized & ~dilate(patch, reach)
    assert not bool(out[margin].any())
    assert int(margin.sum()) > 0.5 * int(oversized.sum())


def _false_removal():  # type: ignore[no-untyped-def]
    """The object removed, and a false removal detected on the room beside it: masks and the
    Gaussians detection would delete (the object's, then the room's under the false mask)."""
    room, _, with_obj, cams, photos, masks = removal_case()
    h, w = cams[0].height, cams[0].width
    false = _box(h, w, h // 2 - 8, h // 2 + 8, 4, 20)
    under = []  # room Gaussians whose centre falls inside the false box in every view
    for c in cams:
        uv, z = c.project(with_obj.means.double())
        x, y = uv[:, 0].round().long(), uv[:, 1].round().long()
        inside = (x >= 0) & (x < w) & (y >= 0) & (y < h) & (z > 0)
        hit = torch.zeros(len(with_obj), dtype=torch.bool)
        hit[inside] = false[y[inside], x[inside]]
        under.append(hit)
    room_false = torch.nonzero(torch.stack(under).all(0)[: len(room)]).squeeze(1)
    removed = torch.cat([torch.arange(len(room), len(with_obj)), room_false])
    views = [UpdateView(c, p, torch.zeros_like(m), m | false)
             for c, p, m in zip(cams, photos, masks, strict=True)]  # fmt: skip
    return with_obj, room, views, removed, room_false, false


def test_verify_keeps_a_false_removal_and_deletes_the_real_one() -> None:
    with_obj, room, views, removed, room_false, false = _false_removal()
    assert len(room_false) > 10
    out = verify(with_obj, [v.camera for v in views], [v.photo for v in views], [v.change for v in views],
                 removed, VerifyConfig())  # fmt: skip
    kept = set(out.removed.tolist())
    assert set(range(len(room), len(with_obj))) <= kept  # the object goes
    assert not kept & set(room_false.tolist())  # the room under the false mask stays
    for m in out.masks:
        assert not bool((m & false).any())
    off = verify(with_obj, [v.camera for v in views], [v.photo for v in views], [v.change for v in views],
                 removed, VerifyConfig(enabled=False))  # fmt: skip
    assert torch.equal(off.removed, removed)


def test_an_update_on_a_false_detection_leaves_the_scene_as_it_was() -> None:
    cam, room, _ = _scene_with_object()
    cams = _views(cam, 3)
    with torch.no_grad():
        photos = [rasterize(room, c).color.clamp(0, 1).float() for c in cams]  # nothing changed
    false = _box(cam.height, cam.width, 20, 50, 30, 60)
    none = torch.zeros_like(false)
    views = [UpdateView(c, p, false.clone(), none) for c, p in zip(cams, photos, strict=True)]
    weight = sum(trace(room, c, false.float()).weights for c in cams)
    removed = torch.nonzero(weight > 0.01).squeeze(1)  # the room's Gaussians that render on the box
    assert len(removed) > 10
    out = update_scene(room, views, removed, FAST)
    assert out.removed == 0 and out.added == 0 and len(out.model) == len(room)
    assert out.verified["kept_pixels"] == 0 and out.verified["masked_pixels"] == 3 * int(false.sum())
    unverified = update_scene(room, views, removed, replace(FAST, verify=VerifyConfig(enabled=False)))
    assert unverified.removed == len(removed) and unverified.added > 0


def test_a_removal_the_photos_do_not_explain_is_kept() -> None:
    """The photos still show the cube, only darker (as a poor render of a standing object looks):
    they disagree with the render on the cube, but deleting it, which reveals the wall, would
    disagree more."""
    room, obj, with_obj, cams, _, masks = removal_case()
    dark = replace(obj, sh=obj.sh.clone())
    dark.sh[:, 0, 0] = 0.3  # red 0.92 -> 0.58
    with torch.no_grad():
        shown = replace(with_obj, sh=torch.cat([room.sh, dark.sh]))
        photos = [rasterize(shown, c).color.clamp(0, 1) for c in cams]
    cube = torch.arange(len(room), len(with_obj))
    args = (list(cams), photos, masks, cube)
    explained = verify(with_obj, *args, VerifyConfig())
    assert len(explained.removed) == 0 and explained.kept_removals == len(cube)  # the cube stays whole
    assert all(not bool(m.any()) for m in explained.masks)  # and its pixels are not re-fitted
    unseen = torch.zeros(len(with_obj), dtype=torch.float64)
    for c, m in zip(cams, masks, strict=True):
        unseen += trace(with_obj, c, m.float()).weights.double()
    hidden = cube[unseen[cube] <= 0]
    assert len(hidden) > 0  # the cube has Gaussians no view sees ...
    per_gaussian = verify(with_obj, *args, VerifyConfig(hidden="detection"))
    assert torch.equal(per_gaussian.removed, hidden)  # ... which detection's decision alone deletes
    unexplained = verify(with_obj, *args, VerifyConfig(explain=False))
    assert torch.equal(unexplained.removed, cube)  # the photos do differ there
