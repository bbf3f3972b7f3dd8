"""Ground truth checked against independent ray geometry, not against the renderer's own output."""

import numpy as np
import pytest
import torch

from scar3d_core.scene import Camera, look_at
from scar3d_core.synthetic import raycast
from scar3d_core.synthetic.generate import change_masks
from scar3d_core.synthetic.layout import make_room
from scar3d_core.synthetic.scene import Material, Part, SceneObject, SceneState, render_view

MAT = Material(raycast.NOISE, 0.1, 3, (0.8, 0.2, 0.2), (0.2, 0.2, 0.8))
HALF_X, HALF_Y, HEIGHT = 2.0, 2.0, 2.5


def _room() -> SceneObject:
    return make_room(HALF_X, HALF_Y, HEIGHT, np.random.default_rng(0))


def _box(oid: int, centre, half) -> SceneObject:  # type: ignore[no-untyped-def]
    part = Part(raycast.BOX, (*half, 0.0), (0.0, 0.0, 0.0), MAT)
    return SceneObject(oid, f"box{oid}", "box", [part], np.array(centre, float))


def _sphere(oid: int, centre, r: float) -> SceneObject:  # type: ignore[no-untyped-def]
    part = Part(raycast.ELLIPSOID, (r, r, r, 0.0), (0.0, 0.0, 0.0), MAT)
    return SceneObject(oid, f"sphere{oid}", "sphere", [part], np.array(centre, float))


def _state(*objects: SceneObject) -> SceneState:
    return SceneState([_room(), *objects], np.array([[0.0, 0.0, 2.2, 0.7]]))


def _rays(cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Origin [3] and unit directions [H*W, 3] through the pixel centres."""
    v, u = np.mgrid[0 : cam.height, 0 : cam.width] + 0.5
    d_cam = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u)], -1).reshape(-1, 3)
    w = cam.world_from_cam.numpy()
    d = d_cam @ w[:3, :3].T
    return w[:3, 3], d / np.linalg.norm(d, axis=1, keepdims=True)


def _t_sphere(o, d, c, r):  # type: ignore[no-untyped-def]
    oc = o - c
    b = d @ oc
    disc = b * b - (oc @ oc - r * r)
    t = -b - np.sqrt(np.maximum(disc, 0))
    return np.where((disc >= 0) & (t > 0), t, np.inf)


def _t_box(o, d, c, h, inside=False):  # type: ignore[no-untyped-def]
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = (c - h - o) / d
        tb = (c + h - o) / d
    t0 = np.minimum(ta, tb).max(1)
    t1 = np.maximum(ta, tb).min(1)
    if inside:
        return t1
    return np.where((t1 >= t0) & (t0 > 0), t0, np.inf)


def _first_hit(cam: Camera, shapes: list[tuple[int, str, tuple]]) -> np.ndarray:  # type: ignore[type-arg]
    """Object id [H, W] of the nearest hit, computed with numpy; the room interior is id 0."""
    o, d = _rays(cam)
    ts = [_t_box(o, d, np.array([0, 0, HEIGHT / 2]), np.array([HALF_X, HALF_Y, HEIGHT / 2]), inside=True)]
    ids = [0]
    for oid, kind, args in shapes:
        ts.append(_t_sphere(o, d, *args) if kind == "sphere" else _t_box(o, d, *args))
        ids.append(oid)
    return np.array(ids)[np.argmin(np.stack(ts), axis=0)].reshape(cam.height, cam.width)


def _cam(eye, target, w: int = 160, h: int = 120) -> Camera:  # type: ignore[no-untyped-def]
    return Camera.from_fov(w, h, 60.0, look_at(torch.tensor(eye, dtype=torch.float64), torch.tensor(target)))


def test_inserted_object_addition_is_where_it_is_hit_first() -> None:
    box = _box(1, (0.0, 0.5, 0.6), (0.3, 0.2, 0.3))
    sphere = _sphere(2, (0.25, 1.0, 0.8), 0.3)  # partly behind the box
    cam = _cam([0.0, -1.5, 1.0], [0.1, 1.0, 0.7])
    before = render_view(_state(box), cam, shade=False)
    after = render_view(_state(box, sphere), cam, shade=False)
    addition, removal = change_masks(before.ids, after.ids, set(), {2})
    expected = _first_hit(
        cam,
        [(1, "box", (box.position, np.array([0.3, 0.2, 0.3]))), (2, "sphere", (sphere.position, 0.3))],
    )
    assert (expected == 2).sum() > 300  # visible, and
    assert (
        (expected == 1) & (_first_hit(cam, [(2, "sphere", (sphere.position, 0.3))]) == 2)
    ).sum() > 100  # occluded in part
    assert (addition != (expected == 2)).sum() <= 2  # silhouette pixels may round either way
    assert not removal.any()
    # Depth agrees with the geometry too.
    o, d = _rays(cam)
    t = _t_sphere(o, d, sphere.position, 0.3).reshape(cam.height, cam.width)
    z = t * (cam.world_from_cam.numpy()[:3, 2] @ d.T).reshape(cam.height, cam.width)
    on = addition & (expected == 2)
    assert np.allclose(after.depth[on], z[on], atol=1e-4)


def test_removed_object_hidden_behind_another_has_empty_removal() -> None:
    wall = _box(1, (0.0, 0.6, 0.7), (0.6, 0.05, 0.6))
    sphere = _sphere(2, (0.0, 1.2, 0.7), 0.15)
    pre, post = _state(wall, sphere), _state(wall)
    front = _cam([0.0, -1.0, 0.7], [0.0, 1.0, 0.7])
    side = _cam([1.5, 1.2, 0.9], [0.0, 1.2, 0.7])
    for cam, visible in ((front, False), (side, True)):
        assert (_first_hit(cam, [(1, "box", (wall.position, np.array([0.6, 0.05, 0.6]))),
                                 (2, "sphere", (sphere.position, 0.15))]) == 2).any() == visible  # fmt: skip
        _, removal = change_masks(
            render_view(pre, cam, shade=False).ids, render_view(post, cam, shade=False).ids, {2}, set()
        )
        assert removal.any() == visible


@pytest.mark.parametrize(
    "kind,size",
    [
        (raycast.CYLINDER, (0.2, 0.3, 0, 0)),
        (raycast.CONE, (0.25, 0.3, 0, 0)),
        (raycast.TORUS, (0.3, 0.08, 0, 0)),
    ],
)
def test_curved_primitives_hit_their_surface(kind: int, size: tuple) -> None:  # type: ignore[type-arg]
    """Every pixel claimed by a part lies on that part's implicit surface."""
    obj = SceneObject(
        1, "p", "p", [Part(kind, size, (0.0, 0.0, 0.0), MAT)], np.array([0.0, 0.8, 0.8]), yaw=0.4
    )
    cam = _cam([0.3, -1.0, 1.6], [0.0, 0.8, 0.8])
    view = render_view(_state(obj), cam, shade=False)
    hit = view.ids == 1
    assert hit.sum() > 300
    o, d = _rays(cam)
    fwd = cam.world_from_cam.numpy()[:3, 2]
    t = view.depth.reshape(-1) / (d @ fwd)
    p = (o + t[:, None] * d)[hit.reshape(-1)] - obj.position
    c, s = np.cos(-0.4), np.sin(-0.4)
    x, y, z = c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], p[:, 2]
    r, h = size[0], size[1]
    if kind == raycast.CYLINDER:
        err = np.minimum(np.abs(np.hypot(x, y) - r) + np.maximum(np.abs(z) - h, 0), np.abs(np.abs(z) - h))
    elif kind == raycast.CONE:
        side = np.abs(np.hypot(x, y) - r * (h - z) / (2 * h))
        err = np.minimum(side, np.abs(z + h) + np.maximum(np.hypot(x, y) - r, 0))
    else:
        err = np.abs(np.hypot(np.hypot(x, y) - r, z) - h)
    assert np.quantile(err, 0.99) < 1e-3
