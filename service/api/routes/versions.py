"""Scene versions: metadata with ETags, the scene, its cameras, the whole bundle, and renders."""

from __future__ import annotations

import io
import re
from typing import Annotated

from fastapi import APIRouter, Header, Query, Request, Response
from fastapi.responses import StreamingResponse

from service.api.deps import ReadSite, SessionDep, StateDep, WriteSite
from service.api.errors import ApiError
from service.api.present import version_public
from service.api.responses import stored_file
from service.api.schemas import VersionPublic
from service.bundles import loaded_bundle, zip_bundle
from service.db import crud
from service.db.models import SceneVersion, Site
from service.versionstore import StoredVersion

router = APIRouter(prefix="/sites/{site}/versions", tags=["versions"])

VersionRef = Annotated[str, "a version number or 'latest'"]
CAMERA_NAME = re.compile(r"^[A-Za-z0-9._-]{1,200}$")


def _version(db: SessionDep, site: Site, ref: str) -> SceneVersion:
    if ref == "latest":
        version = crud.latest_version(db, site.id)
        if version is None:
            raise ApiError(
                404, "no-version", f"site {site.name!r} has no version yet; upload a baseline first"
            )
        return version
    if not (ref.isascii() and ref.isdigit()):
        raise ApiError(422, "validation-error", f"{ref!r} is not a version number or 'latest'")
    version = crud.get_version(db, site.id, int(ref))
    if version is None:
        raise ApiError(
            404, "version-not-found", f"site {site.name!r} has no version {ref}; GET .../versions lists them"
        )
    return version


def _etag(version: SceneVersion) -> str:
    return f'"{version.number}"'


def _not_modified(version: SceneVersion, if_none_match: str | None) -> bool:
    if not if_none_match:
        return False
    tags = {t.strip().removeprefix("W/") for t in if_none_match.split(",")}
    return "*" in tags or _etag(version) in tags


IfNoneMatch = Annotated[str | None, Header(alias="If-None-Match")]


@router.get("", response_model=list[VersionPublic])
def list_versions(site: ReadSite, db: SessionDep) -> list[VersionPublic]:
    return [version_public(site, v) for v in crud.list_versions(db, site.id)]


@router.get("/{ref}", response_model=VersionPublic, responses={304: {"description": "Not modified"}})
def get_version(ref: VersionRef, site: ReadSite, db: SessionDep, response: Response,
                if_none_match: IfNoneMatch = None) -> VersionPublic | Response:  # fmt: skip
    """A version's metadata; `latest` follows the newest. ETag = the version number."""
    version = _version(db, site, ref)
    headers = {"ETag": _etag(version), "Cache-Control": "no-cache"}
    if _not_modified(version, if_none_match):
        return Response(status_code=304, headers=headers)
    response.headers.update(headers)
    return version_public(site, version)


def _file(state: StateDep, version: SceneVersion, name: str, media: str, download: str) -> Response:
    headers = {"ETag": _etag(version), "Content-Disposition": f'attachment; filename="{download}"'}
    stored = StoredVersion.open(state.storage, version.location)
    if stored.files is None and state.storage.is_local:  # a version stored as a plain folder
        return stored_file(state.storage, f"{version.location}/{name}", media, headers)
    size = stored.listing().get(name)
    if size is None:
        raise ApiError(404, "file-not-found", f"version {version.number} has no {name}")
    headers["Content-Length"] = str(size)
    return StreamingResponse(stored.iter_file(name), media_type=media, headers=headers)


@router.get(
    "/{ref}/scene.ply",
    response_class=Response,
    responses={200: {"content": {"application/octet-stream": {}}}},
)
def scene_ply(ref: VersionRef, site: ReadSite, db: SessionDep, state: StateDep) -> Response:
    version = _version(db, site, ref)
    return _file(
        state, version, "scene.ply", "application/octet-stream", f"{site.name}-v{version.number}.ply"
    )


@router.get(
    "/{ref}/cameras.json", response_class=Response, responses={200: {"content": {"application/json": {}}}}
)
def cameras_json(ref: VersionRef, site: ReadSite, db: SessionDep, state: StateDep) -> Response:
    version = _version(db, site, ref)
    return _file(
        state, version, "cameras.json", "application/json", f"{site.name}-v{version.number}-cameras.json"
    )


@router.get(
    "/{ref}/bundle.zip", response_class=Response, responses={200: {"content": {"application/zip": {}}}}
)
def bundle_zip(ref: VersionRef, site: ReadSite, db: SessionDep, state: StateDep) -> Response:
    """The complete bundle (manifest, scene, cameras, sfm/, images/) as one zip."""
    version = _version(db, site, ref)
    folder = f"{site.name}-v{version.number}"
    archive = zip_bundle(state.storage, version.location, folder)

    def chunks() -> io.BufferedIOBase:  # type: ignore[misc]
        try:
            while chunk := archive.read(1 << 20):
                yield chunk
        finally:
            archive.close()

    headers = {"ETag": _etag(version), "Content-Disposition": f'attachment; filename="{folder}.zip"'}
    return StreamingResponse(chunks(), media_type="application/zip", headers=headers)  # type: ignore[arg-type]


@router.get("/{ref}/render", response_class=Response, responses={200: {"content": {"image/png": {}}}})
def render(
    ref: VersionRef,
    site: ReadSite,
    db: SessionDep,
    state: StateDep,
    request: Request,
    camera: Annotated[str, Query(description="Name of a camera in the version's cameras.json.")],
    width: Annotated[int | None, Query(ge=16, le=8192, description="Output width (aspect kept).")] = None,
) -> Response:
    """A PNG of the version's scene seen from one of its cameras."""
    import torch

    from scar3d_core.render import rasterize
    from scar3d_core.scene.imageio import encode_png

    version = _version(db, site, ref)
    if not CAMERA_NAME.match(camera):
        raise ApiError(422, "validation-error", "camera: a camera name from cameras.json")
    bundle = loaded_bundle(state.settings, state.storage, version.location)
    by_name = {c.name: c for c in bundle.cameras}
    by_stem = {c.name.rsplit(".", 1)[0]: c for c in bundle.cameras}
    cam = by_name.get(camera) or by_stem.get(camera)
    if cam is None:
        raise ApiError(404, "camera-not-found", f"version {version.number} has no camera {camera!r}; "
                       "GET .../cameras.json lists them")  # fmt: skip
    if width is not None and width != cam.width:
        cam = cam.scaled(width, max(1, round(cam.height * width / cam.width)))
    if cam.width * cam.height > state.settings.max_render_pixels:
        raise ApiError(
            422,
            "render-too-large",
            f"{cam.width}x{cam.height} is over the render limit; pass a smaller width",
        )
    with torch.no_grad():
        color = rasterize(bundle.model, cam).color.clamp(0, 1)
    headers = {"ETag": f'"{version.number}-{cam.name}-{cam.width}"', "Cache-Control": "max-age=86400"}
    return Response(encode_png(color), media_type="image/png", headers=headers)


def _pin(db: SessionDep, site: Site, ref: str, pinned: bool) -> VersionPublic:
    version = _version(db, site, ref)
    version.pinned = pinned
    db.flush()
    return version_public(site, version)


@router.put("/{ref}/pin", response_model=VersionPublic)
def pin_version(ref: VersionRef, site: WriteSite, db: SessionDep) -> VersionPublic:
    """Keep the version whatever the retention policy says, until it is unpinned."""
    return _pin(db, site, ref, True)


@router.delete("/{ref}/pin", response_model=VersionPublic)
def unpin_version(ref: VersionRef, site: WriteSite, db: SessionDep) -> VersionPublic:
    """Let the retention policy decide about the version again."""
    return _pin(db, site, ref, False)
