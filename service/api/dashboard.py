"""The dashboard: server-rendered pages at `/` for a person with a key (docs/dashboard.md).

Sites, their version history with a thumbnail per version, jobs with state and progress, and a job
page with each view's photo, baseline render and change overlay, the change objects, the rerun
viewer link and the latest version's downloads. Plain HTML built here (every value through
`html.escape`), one inline style sheet, no script: a running job's page reloads itself with
`<meta http-equiv="refresh">`. The key is kept in an HttpOnly, SameSite=Strict cookie and checked
exactly as the API checks its `Authorization` header; none of these routes is in the OpenAPI
document.
"""

from __future__ import annotations

import html
import io
import logging
import threading
from collections.abc import Callable, Coroutine, Iterable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Annotated, Any, Literal
from urllib.parse import quote, urlparse

import numpy as np
from fastapi import APIRouter, Depends, Form, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, RedirectResponse
from fastapi.routing import APIRoute
from PIL import Image
from sqlalchemy.exc import DBAPIError

from service.api.deps import (
    AppState,
    SessionDep,
    StateDep,
    principal_for_key,
    readable_job,
    readable_site,
)
from service.api.errors import ApiError, database_unavailable
from service.api.routes import jobs as job_routes
from service.api.routes import versions as version_routes
from service.db import crud
from service.db.models import Job, SceneVersion, Site
from service.gc import RESULT_EXPIRED
from service.images import ADDITION_RGB, REMOVAL_RGB, overlay
from service.logs import log_event
from service.security import Principal
from service.versionstore import THUMBS

log = logging.getLogger("scar3d.dashboard")

COOKIE = "scar3d_key"
"""Name of the session cookie; it holds the key itself (HttpOnly, SameSite=Strict)."""
UNFINISHED = ("queued", "running")


@dataclass(frozen=True)
class DashboardConfig:
    """The dashboard's display settings."""

    thumb_width: int = 160
    """Width in pixels of a version's thumbnail (its first camera rendered, aspect kept)."""
    view_width: int = 320
    """Width in CSS pixels of a view's photo, render and overlay on the job page."""
    overlay_alpha: float = 0.55
    """Weight of the addition/removal tint over the photo in a changed pixel."""
    refresh_s: int = 3
    """A page with a queued or running job reloads itself this often."""
    jobs_listed: int = 100
    """Newest jobs shown on a site's page."""
    image_max_age_s: int = 3600
    """Browser cache lifetime of the images (a result or a version never changes)."""


CONFIG = DashboardConfig()

DOWNLOADS: dict[str, Callable[..., Response]] = {
    "scene.ply": version_routes.scene_ply,
    "cameras.json": version_routes.cameras_json,
    "bundle.zip": version_routes.bundle_zip,
}
DownloadName = Literal["scene.ply", "cameras.json", "bundle.zip"]
ViewImage = Literal["photo", "render", "overlay"]
TargetImage = Literal["render", "overlay"]

_thumb_lock = threading.Lock()

STYLE = """
body{font-family:system-ui,sans-serif;margin:0;color:#222;background:#fafafa}
header{background:#263238;color:#fff;padding:.6em 1.5em;display:flex;gap:1.5em;align-items:center}
header a{color:#fff;font-weight:600;text-decoration:none}header form{margin-left:auto}
main{padding:1em 1.5em}table{border-collapse:collapse;margin:.5em 0 1.5em}
td,th{border-bottom:1px solid #ddd;padding:4px 10px;text-align:left;vertical-align:top}
th{background:#eceff1}img.thumb{background:#ddd}
img.view,img.target{display:block;background:#ddd}.error{color:#b00020}.muted{color:#777}
.swatch{display:inline-block;width:1em;height:1em;vertical-align:middle;margin:0 .3em}
.state-succeeded{color:#2e7d32}.state-failed{color:#b00020}.state-cancelled{color:#777}
form.login{max-width:28em;margin:4em auto;background:#fff;padding:1.5em;border:1px solid #ddd}
form.login input[type=password]{width:100%;padding:.4em;margin:.5em 0;box-sizing:border-box}
"""


class LoginRequired(Exception):
    """The request has no valid session: answer with the login form."""


class HtmlErrorRoute(APIRoute):
    """A route whose errors are HTML pages with the right status, never problem+json or a trace."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        """The default handler, wrapped to turn our errors into pages."""
        handler = super().get_route_handler()

        async def handle(request: Request) -> Response:
            try:
                return await handler(request)
            except LoginRequired:
                return _login_page(status=401, next_path=request.url.path)
            except ApiError as exc:
                return _error_page(exc.status, exc.title, exc.detail)
            except RequestValidationError:
                return _error_page(404, "Not found", "there is no such page")
            except DBAPIError as exc:
                if not database_unavailable(exc):
                    raise
                log.warning(log_event("database_unavailable", path=request.url.path))
                return _error_page(503, "Service unavailable", "the database cannot be reached right now; "
                                   "reload this page in a moment")  # fmt: skip
            except Exception as exc:
                log.exception(log_event("unhandled_error", path=request.url.path, error=type(exc).__name__))
                return _error_page(
                    500, "Internal error", "the server failed to show this page; it has been logged"
                )

        return handle


router = APIRouter(include_in_schema=False, route_class=HtmlErrorRoute)


# Sessions


def _session(request: Request, state: StateDep, db: SessionDep) -> Principal | None:
    """The principal of the request's cookie, or None without a (valid) one."""
    key = request.cookies.get(COOKIE, "")
    if not key:
        return None
    try:
        return principal_for_key(key, state, db)
    except ApiError:
        return None


SessionPrincipal = Annotated[Principal | None, Depends(_session)]


def _viewer(principal: SessionPrincipal) -> Principal:
    """The logged-in principal (LoginRequired otherwise)."""
    if principal is None:
        raise LoginRequired()
    return principal


Viewer = Annotated[Principal, Depends(_viewer)]


def _local_path(path: str) -> str:
    """`path` when it is a path on this server (never another site: no open redirect), else '/'."""
    if path.startswith("/") and not path.startswith("//") and "\\" not in path:
        return path
    return "/"


def _secure(request: Request, state: AppState) -> bool:
    """Whether the cookie must be Secure: the request (or the public address) is https."""
    return request.url.scheme == "https" or state.settings.public_url.startswith("https://")


def _check_origin(request: Request, state: AppState) -> None:
    """Refuse a form posted from another site (403): a browser names the page's origin in `Origin`."""
    origin = request.headers.get("origin")
    if origin is None:
        return
    ours = {urlparse(str(request.base_url)).netloc, urlparse(state.settings.public_url).netloc} - {""}
    if urlparse(origin).netloc not in ours:
        raise ApiError(403, "forbidden", "this form was sent from another site; log in on this server's page")


@router.post("/login")
def login(
    request: Request,
    state: StateDep,
    db: SessionDep,
    key: Annotated[str, Form()] = "",
    next_path: Annotated[str, Form(alias="next")] = "/",
) -> Response:
    """Check the key as the API does; set the session cookie and go on, or the form again (401)."""
    _check_origin(request, state)
    key = key.strip()
    try:
        principal_for_key(key, state, db)
    except ApiError:
        return _login_page(
            status=401, next_path=next_path, message="that key is not valid (revoked or mistyped)"
        )
    response = RedirectResponse(_local_path(next_path), status_code=303)
    response.set_cookie(
        COOKIE, key, httponly=True, samesite="strict", secure=_secure(request, state), path="/"
    )
    return response


@router.post("/logout")
def logout(request: Request, state: StateDep) -> Response:
    """Clear the session cookie; back to the login form."""
    _check_origin(request, state)
    response = RedirectResponse("/", status_code=303)
    response.delete_cookie(COOKIE, httponly=True, samesite="strict", secure=_secure(request, state), path="/")
    return response


# Pages


@router.get("/", response_class=HTMLResponse)
def home(db: SessionDep, principal: SessionPrincipal) -> Response:
    """The sites the key may see, or the login form without a session."""
    if principal is None:
        return _login_page()
    rows = []
    for site in crud.list_sites(db, None if principal.admin else principal.site_id):
        latest = crud.latest_version(db, site.id)
        rows.append([
            _link(_site_url(site), site.name),
            _e(site.description),
            _e(latest.number if latest else "none"),
            _e(crud.count_versions(db, site.id)),
            _e(_when(site.created_at)),
        ])  # fmt: skip
    body = "<h1>Sites</h1>" + (
        _table(["site", "description", "latest version", "versions", "created"], rows)
        if rows
        else "<p class=muted>No sites yet.</p>"
    )
    return _html(_page("Sites", body, principal))


@router.get("/ui/sites/{site}", response_class=HTMLResponse)
def site_page(site: str, db: SessionDep, principal: Viewer) -> Response:
    """A site's version history (with thumbnails), its jobs and the latest version's downloads."""
    row = readable_site(site, db, principal)
    versions = list(crud.list_versions(db, row.id))
    jobs = list(crud.list_jobs(db, row.id, None, CONFIG.jobs_listed))
    latest = versions[-1] if versions else None
    body = f"<h1>Site {_e(row.name)}</h1><p>{_e(row.description)}</p>"
    body += "<h2>Versions</h2>" + (
        _versions_table(row, versions) if versions else "<p class=muted>No version yet.</p>"
    )
    body += "<h2>Jobs</h2>" + (_jobs_table(jobs) if jobs else "<p class=muted>No jobs yet.</p>")
    body += _downloads(row, latest)
    refresh = CONFIG.refresh_s if any(j.state in UNFINISHED for j in jobs) else None
    return _html(_page(f"Site {row.name}", body, principal, refresh))


@router.get("/ui/jobs/{job_id}", response_class=HTMLResponse)
def job_page(job_id: str, request: Request, db: SessionDep, state: StateDep, principal: Viewer) -> Response:
    """A job's state and progress; once it has succeeded its views, change objects and links."""
    job = readable_job(job_id, db, principal)
    site = crud.site_by_id(db, job.site_id)
    assert site is not None  # a job's site is deleted with it
    body = f"<h1>Job {_e(job.public_id)}</h1>" + _job_summary(job, site)
    if job.state == "succeeded" and job.result_location:
        doc = job_routes._result_doc(state, job)
        body += _legend() + _views_table(job, doc.get("views", []))
        body += _targets_table(job, doc.get("targets", []))
        body += "<h2>Change objects</h2>" + _objects_table(doc.get("objects", []))
        body += _recording_link(state, job, request)
    elif (job.summary or {}).get(RESULT_EXPIRED):
        body += (
            f"<p class=muted>The change result (masks, renders, recording) was deleted on "
            f"{_e(str(job.summary[RESULT_EXPIRED]))} by the retention rule; the summary above remains.</p>"
        )
    if job.result_version is not None:
        body += (
            f"<p>New version: {_link(_site_url(site) + f'#v{job.result_version}', job.result_version)}</p>"
        )
    body += _downloads(site, crud.latest_version(db, site.id))
    refresh = CONFIG.refresh_s if job.state in UNFINISHED else None
    return _html(_page(f"Job {job.public_id}", body, principal, refresh))


# Images and downloads (cookie-authenticated copies of the API's files)


@router.get("/ui/jobs/{job_id}/views/{name}/{kind}.png")
def view_image(job_id: str, name: str, kind: ViewImage, db: SessionDep, state: StateDep,
               principal: Viewer) -> Response:  # fmt: skip
    """A view's photo or baseline render (the API's file), or the photo with the masks tinted."""
    job = readable_job(job_id, db, principal)
    if kind != "overlay":
        response = job_routes.view_image(job, state, name, kind)
    else:
        response = Response(_overlay_png(state, job, name), media_type="image/png")
    response.headers["Cache-Control"] = f"private, max-age={CONFIG.image_max_age_s}"
    return response


@router.get("/ui/jobs/{job_id}/targets/{name}/{kind}.png")
def target_image(job_id: str, name: str, kind: TargetImage, db: SessionDep, state: StateDep,
                 principal: Viewer) -> Response:  # fmt: skip
    """The baseline render at one of the batch's target cameras (the API's file), or it with the
    masks tinted."""
    job = readable_job(job_id, db, principal)
    if kind == "render":
        response = job_routes.target_image(job, state, name, kind)
    else:
        response = Response(_overlay_png(state, job, name, "targets", "render"), media_type="image/png")
    response.headers["Cache-Control"] = f"private, max-age={CONFIG.image_max_age_s}"
    return response


@router.get("/ui/sites/{site}/versions/{ref}/thumb.png")
def thumbnail(site: str, ref: str, db: SessionDep, state: StateDep, principal: Viewer) -> Response:
    """The version rendered from its first camera, CONFIG.thumb_width wide (cached in storage)."""
    row = readable_site(site, db, principal)
    version = version_routes._version(db, row, ref)
    headers = {"Cache-Control": f"private, max-age={CONFIG.image_max_age_s}"}
    return Response(_thumbnail_png(state, version), media_type="image/png", headers=headers)


@router.get("/ui/sites/{site}/versions/{ref}/{file}")
def download(site: str, ref: str, file: DownloadName, db: SessionDep, state: StateDep,
             principal: Viewer) -> Response:  # fmt: skip
    """A version's scene.ply, cameras.json or bundle.zip, streamed as the API's download route does."""
    row = readable_site(site, db, principal)
    return DOWNLOADS[file](ref=ref, site=row, db=db, state=state)


def _overlay_png(state: AppState, job: Job, name: str, folder: str = "views", under: str = "photo") -> bytes:
    """The PNG of a view's photo (or a target's render: `folder` "targets", `under` "render") with the
    addition and removal pixels tinted (404 for no such view)."""
    location = job_routes._require_result(job)
    what = "view" if folder == "views" else "target"
    if not job_routes.VIEW_NAME.match(name) or name in (".", ".."):
        raise ApiError(404, f"{what}-not-found", f"job {job.public_id} has no {what} {name!r}")
    keys = {kind: f"{location}/{folder}/{name}/{kind}.png" for kind in (under, "addition", "removal")}
    if not all(state.storage.exists(key) for key in keys.values()):
        detail = f"job {job.public_id} has no {under} and masks for {what} {name!r}"
        raise ApiError(404, f"{what}-not-found", detail)
    photo, addition, removal = (
        np.array(Image.open(io.BytesIO(state.storage.read_bytes(keys[kind]))).convert(mode))
        for kind, mode in ((under, "RGB"), ("addition", "L"), ("removal", "L"))
    )
    buffer = io.BytesIO()
    overlay(photo, addition, removal, CONFIG.overlay_alpha).save(buffer, format="PNG")
    return buffer.getvalue()


def _thumbnail_key(version: SceneVersion) -> str:
    """Storage key of a version's thumbnail: outside the version's folder (its bundle.zip stays as it is)."""
    return f"{THUMBS}/{version.location}/first-camera-w{CONFIG.thumb_width}.png"


def _thumbnail_png(state: AppState, version: SceneVersion) -> bytes:
    """The cached thumbnail's bytes, rendered and stored on first use (one render at a time)."""
    key = _thumbnail_key(version)
    with _thumb_lock:
        if state.storage.exists(key):
            return state.storage.read_bytes(key)
        png = _render_thumbnail(state, version)
        try:
            state.storage.put_bytes(key, png)
        except Exception as exc:  # a cache that cannot be written still answers the request
            log.warning(log_event("thumbnail_not_cached", version=version.number, error=type(exc).__name__))
        return png


def _render_thumbnail(state: AppState, version: SceneVersion) -> bytes:
    """A PNG of the version's scene seen from its first camera, CONFIG.thumb_width wide."""
    import torch

    from scar3d_core.render import rasterize
    from scar3d_core.scene.imageio import encode_png
    from service.bundles import loaded_bundle

    bundle = loaded_bundle(state.settings, state.storage, version.location)
    if not bundle.cameras:
        raise ApiError(404, "camera-not-found", f"version {version.number} has no camera to render from")
    cam = bundle.cameras[0]
    width = min(CONFIG.thumb_width, cam.width)
    cam = cam.scaled(width, max(1, round(cam.height * width / cam.width)))
    with torch.no_grad():
        color = rasterize(bundle.model, cam).color.clamp(0, 1)
    return encode_png(color)


# HTML pieces


def _e(value: object) -> str:
    """`value` as HTML text, quotes escaped too (safe in attributes)."""
    return html.escape(str(value), quote=True)


def _link(href: str, text: object, extra: str = "") -> str:
    """An <a> to `href` (a URL built here) showing `text`."""
    return f'<a href="{_e(href)}"{extra}>{_e(text)}</a>'


def _when(moment: datetime | None) -> str:
    """A timestamp as 'YYYY-MM-DD HH:MM:SS UTC', or '' for none."""
    return "" if moment is None else moment.strftime("%Y-%m-%d %H:%M:%S UTC")


def _site_url(site: Site) -> str:
    return f"/ui/sites/{quote(site.name, safe='')}"


def _job_url(job_id: str) -> str:
    return f"/ui/jobs/{quote(job_id, safe='')}"


def _table(headers: list[str], rows: Iterable[list[str]], attrs: str = "") -> str:
    """A table of already-escaped cells."""
    head = "".join(f"<th>{_e(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{cell}</td>" for cell in row) + "</tr>" for row in rows)
    return f"<table{attrs}>{f'<tr>{head}</tr>' if any(headers) else ''}{body}</table>"


def _progress(job: Job) -> str:
    """A progress bar with the percentage beside it."""
    percent = f"{100 * job.progress:.0f}%"
    return f'<progress value="{job.progress:.4f}" max="1">{percent}</progress> {percent}'


def _state(job: Job) -> str:
    return f'<span class="state-{_e(job.state)}">{_e(job.state)}</span>'


def _versions_table(site: Site, versions: list[SceneVersion]) -> str:
    """Newest first: thumbnail, number, parent, created, Gaussians, cameras, the job that made it."""
    rows = []
    for v in reversed(versions):
        base = f"{_site_url(site)}/versions/{v.number}"
        thumb = (f'<img class="thumb" loading="lazy" width="{CONFIG.thumb_width}" src="{_e(base)}/thumb.png" '
                 f'alt="version {v.number}">')  # fmt: skip
        rows.append([
            thumb, f'<span id="v{v.number}">{v.number}</span>', _e("" if v.parent is None else v.parent),
            _e(_when(v.created_at)), _e(v.gaussians), _e(v.cameras),
            _link(_job_url(v.job_id), v.job_id) if v.job_id else "",
        ])  # fmt: skip
    headers = ["thumbnail", "version", "parent", "created", "gaussians", "cameras", "job"]
    return _table(headers, rows, ' class="versions"')


def _jobs_table(jobs: list[Job]) -> str:
    """Newest first: id, kind, state, stage, progress, created."""
    rows = [
        [_link(_job_url(j.public_id), j.public_id), _e(j.kind), _state(j), _e(j.stage), _progress(j),
         _e(_when(j.created_at))]
        for j in jobs
    ]  # fmt: skip
    return _table(["job", "kind", "state", "stage", "progress", "created"], rows, ' class="jobs"')


def _downloads(site: Site, latest: SceneVersion | None) -> str:
    """Links to the latest version's scene, cameras and bundle (the dashboard's download route)."""
    if latest is None:
        return ""
    base = f"{_site_url(site)}/versions/{latest.number}"
    links = " · ".join(_link(f"{base}/{name}", name, f' class="download" download data-file="{name}"')
                       for name in DOWNLOADS)  # fmt: skip
    return f"<h2>Downloads of version {latest.number} (latest)</h2><p>{links}</p>"


def _job_summary(job: Job, site: Site) -> str:
    """The job's facts as a two-column table."""
    facts = [
        ("site", _link(_site_url(site), site.name)),
        ("kind", _e(job.kind)),
        ("state", _state(job)),
        ("stage", _e(job.stage)),
        ("progress", _progress(job)),
        ("attempts", _e(job.attempts)),
        ("created", _e(_when(job.created_at))),
        ("started", _e(_when(job.started_at))),
        ("finished", _e(_when(job.finished_at))),
        ("base version", _e("" if job.base_version is None else job.base_version)),
    ]
    if job.error:
        facts.append(("error", f'<span class="error">{_e(job.error)}</span>'))
    return _table(["", ""], ([f"<b>{k}</b>", v] for k, v in facts), ' class="job"')


def _legend() -> str:
    """What the two tints mean."""

    def swatch(rgb: tuple[int, int, int]) -> str:
        return f'<span class="swatch" style="background:rgb{rgb}"></span>'

    return (f"<h2>Views</h2><p>Overlay: {swatch(ADDITION_RGB)}addition {swatch(REMOVAL_RGB)}removal "
            f"(tint weight {CONFIG.overlay_alpha}).</p>")  # fmt: skip


def _view_cell(job: Job, folder: str, kind: str, present: bool) -> str:
    """An <img> of one of a view's pictures, or a note when the result has none."""
    if not present:
        return '<span class="muted">not stored</span>'
    src = f"{_job_url(job.public_id)}/views/{quote(folder, safe='')}/{kind}.png"
    return (f'<img class="view {kind}" data-view="{_e(folder)}" loading="lazy" '
            f'width="{CONFIG.view_width}" src="{_e(src)}" alt="{_e(kind)} of {_e(folder)}">')  # fmt: skip


def _views_table(job: Job, views: list[dict[str, Any]]) -> str:
    """Per view: name, share changed, photo, baseline render, overlay; unregistered views say why."""
    rows = []
    for entry in views:
        masks = entry.get("masks") or {}
        name = _e(entry.get("name", ""))
        if not masks:
            reason = _e(entry.get("reason") or entry.get("status") or "not registered")
            rows.append([name, f'<span class="error">{reason}</span>', "", "", ""])
            continue
        folder = Path(next(iter(masks.values()))).parent.name
        share = f"{100 * float(entry.get('changed_fraction', 0.0)):.1f}% changed"
        has_overlay = all(k in masks for k in ("photo", "addition", "removal"))
        rows.append([
            f"{name}<br><span class=muted>{_e(share)}</span>",
            _view_cell(job, folder, "photo", "photo" in masks),
            _view_cell(job, folder, "render", "render" in masks),
            _view_cell(job, folder, "overlay", has_overlay),
        ])  # fmt: skip
    return _table(["view", "photo", "baseline render", "changes"], rows, ' class="views"')


def _targets_table(job: Job, targets: list[dict[str, Any]]) -> str:
    """Per extra target camera of the batch: name, share changed, the baseline render there and the
    render with the masks tinted (a target has no photo)."""
    rows = []
    for entry in targets:
        masks = entry.get("masks") or {}
        if "render" not in masks:
            continue
        folder = Path(masks["render"]).parent.name
        share = f"{100 * float(entry.get('changed_fraction', 0.0)):.1f}% changed"
        base = f"{_job_url(job.public_id)}/targets/{quote(folder, safe='')}"
        cells = [
            f'<img class="target {kind}" data-view="{_e(folder)}" loading="lazy" width="{CONFIG.view_width}" '
            f'src="{_e(base)}/{kind}.png" alt="{_e(kind)} at target {_e(folder)}">'
            for kind in ("render", "overlay")
        ]
        rows.append([f"{_e(entry.get('name', ''))}<br><span class=muted>{_e(share)}</span>", *cells])
    if not rows:
        return ""
    header = ["target", "baseline render", "changes"]
    return "<h2>Target cameras</h2>" + _table(header, rows, ' class="targets"')


def _box(obj: dict[str, Any]) -> str:
    """An object's axis-aligned 3D box as '(x, y, z) – (x, y, z)'."""

    def point(values: list[float]) -> str:
        return "(" + ", ".join(f"{float(v):.2f}" for v in values) + ")"

    return f"{point(obj.get('box_min', []))} – {point(obj.get('box_max', []))}"


def _objects_table(objects: list[dict[str, Any]]) -> str:
    """Id, label, 3D box and views of each change object."""
    if not objects:
        return "<p class=muted>No change found.</p>"
    rows = [
        [_e(o.get("id")), _e(o.get("label")), _e(_box(o)), _e(", ".join(map(str, o.get("views", []))))]
        for o in objects
    ]
    return _table(["id", "label", "3D box (min – max)", "views"], rows, ' class="objects"')


def _recording_link(state: AppState, job: Job, request: Request) -> str:
    """The link that opens the job's rerun recording in the rerun web viewer (when one was written)."""
    links = job_routes._recording_links(state, job, request)
    if "viewer" not in links or not state.storage.exists(f"{job.result_location}/recording.rrd"):
        return "<p class=muted>No rerun recording for this job.</p>"
    viewer = _link(links["viewer"], "open the recording in the rerun web viewer",
                   ' class="viewer" target="_blank" rel="noopener noreferrer"')  # fmt: skip
    return f"<h2>Recording</h2><p>{viewer}</p>"


def _who(principal: Principal) -> str:
    """Whose session this is, for the top bar."""
    return "admin" if principal.admin else f"site key ({principal.scope})"


def _page(title: str, body: str, principal: Principal | None = None, refresh_s: int | None = None) -> str:
    """A whole page: head (style, optional refresh), the top bar with logout, `body`."""
    refresh = f'<meta http-equiv="refresh" content="{refresh_s}">' if refresh_s else ""
    bar = '<header><a href="/">scar3d</a>'
    if principal is not None:
        bar += (f'<span>{_e(_who(principal))}</span><form method="post" action="/logout">'
                '<button type="submit">Log out</button></form>')  # fmt: skip
    bar += "</header>"
    return (f'<!doctype html><html lang="en"><head><meta charset="utf-8">{refresh}'
            f"<title>{_e(title)} · scar3d</title><style>{STYLE}</style></head>"
            f"<body>{bar}<main>{body}</main></body></html>")  # fmt: skip


def _html(page: str, status: int = 200) -> HTMLResponse:
    """The page, never stored by shared caches (it shows what one key may see)."""
    return HTMLResponse(page, status_code=status, headers={"Cache-Control": "private, no-store"})


def _login_page(status: int = 200, next_path: str = "/", message: str = "") -> HTMLResponse:
    """The login form; after logging in the browser goes on to `next_path`."""
    note = f'<p class="error">{_e(message)}</p>' if message else ""
    form = (f'<form class="login" method="post" action="/login"><h1>scar3d</h1>{note}'
            '<label>API key<input type="password" name="key" autocomplete="off" required autofocus></label>'
            f'<input type="hidden" name="next" value="{_e(_local_path(next_path))}">'
            "<button type=submit>Log in</button>"
            '<p class="muted">A site key shows its site; the admin key every site.</p></form>')  # fmt: skip
    return _html(_page("Log in", form), status)


def _error_page(status: int, title: str, detail: str) -> HTMLResponse:
    """The page of every error: status, title and what to do, nothing else."""
    body = (f'<h1 class="error">{status} {_e(title)}</h1><p>{_e(detail)}</p>'
            '<p><a href="/">Back to the sites</a></p>')  # fmt: skip
    return _html(_page(title, body), status)
