"""Shared dependencies of the routes, as `Annotated` aliases (STYLE.md)."""

from __future__ import annotations

import hmac
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session, sessionmaker

from service.api.errors import ApiError
from service.config import Settings
from service.db import crud
from service.db.models import Job, Site
from service.security import Principal, hash_key, key_prefix, matches
from service.storage import Storage


def _no_dispatch(public_id: str, kind: str) -> None:
    """The embedded pool finds new jobs in the database by itself."""


@dataclass
class AppState:
    settings: Settings
    factory: sessionmaker[Session]
    storage: Storage
    dispatch: Callable[[str, str], None] = _no_dispatch
    """Called with (job id, kind) once a new job is committed (the Celery executor enqueues it)."""


def get_state(request: Request) -> AppState:
    return request.app.state.scar3d  # type: ignore[no-any-return]


StateDep = Annotated[AppState, Depends(get_state)]


def get_db(state: StateDep) -> Iterator[Session]:
    """A session per request, committed when the route returns without an error."""
    with state.factory() as session:
        try:
            yield session
            session.commit()
        except BaseException:
            session.rollback()
            raise


SessionDep = Annotated[Session, Depends(get_db, scope="function")]
"""Committed before the response is sent, so a failed commit is an error answer, not a lost one."""


def _unauthorized(detail: str) -> ApiError:
    return ApiError(401, "unauthorized", detail, headers={"WWW-Authenticate": 'Bearer realm="scar3d"'})


def get_principal(request: Request, state: StateDep, db: SessionDep) -> Principal:
    """Who sent the request's `Authorization: Bearer <key>` (401 without a valid key)."""
    header = request.headers.get("authorization", "")
    scheme, _, key = header.partition(" ")
    if scheme.lower() != "bearer" or not key.strip():
        raise _unauthorized("send an API key as 'Authorization: Bearer <key>'")
    return principal_for_key(key.strip(), state, db)


def principal_for_key(key: str, state: AppState, db: Session) -> Principal:
    """Who holds `key`: the admin or a site key (401 when it is unknown or revoked); the API's header
    and the dashboard's cookie are both checked here."""
    admin = state.settings.admin_key_value()
    if admin is not None and hmac.compare_digest(hash_key(key).encode(), hash_key(admin).encode()):
        return Principal(admin=True, scope="write")
    prefix = key_prefix(key)
    row = crud.key_by_prefix(db, prefix) if prefix else None
    if row is None or not matches(key, row.hash):
        raise _unauthorized("the API key is not valid (revoked, mistyped, or for another server)")
    return Principal(admin=False, site_id=row.site_id, scope=row.scope, key_id=row.id)


PrincipalDep = Annotated[Principal, Depends(get_principal)]


def require_admin(principal: PrincipalDep) -> Principal:
    if not principal.admin:
        raise ApiError(403, "forbidden", "this needs the admin key")
    return principal


AdminDep = Annotated[Principal, Depends(require_admin)]

NO_ACCESS = "this key has no access to that site"


def _site(db: Session, principal: Principal, name: str) -> Site:
    site = crud.get_site(db, name)
    if not principal.admin and (site is None or site.id != principal.site_id):
        raise ApiError(403, "forbidden", NO_ACCESS)  # the same answer whether or not the site exists
    if site is None:
        raise ApiError(404, "site-not-found", f"no site named {name!r}; create it with POST /v1/sites")
    return site


def readable_site(site: str, db: SessionDep, principal: PrincipalDep) -> Site:
    return _site(db, principal, site)


def writable_site(site: str, db: SessionDep, principal: PrincipalDep) -> Site:
    row = _site(db, principal, site)
    if not principal.can_write(row.id):
        raise ApiError(403, "forbidden", "this key may read the site but not upload to it (scope 'read')")
    return row


ReadSite = Annotated[Site, Depends(readable_site)]
WriteSite = Annotated[Site, Depends(writable_site)]


def _job(db: Session, principal: Principal, job_id: str) -> Job:
    job = crud.get_job(db, job_id)
    if job is None:
        raise ApiError(404, "job-not-found", f"no job {job_id!r}")
    if not principal.can_read(job.site_id):
        raise ApiError(403, "forbidden", "this key has no access to that job")
    return job


def readable_job(job_id: str, db: SessionDep, principal: PrincipalDep) -> Job:
    return _job(db, principal, job_id)


def writable_job(job_id: str, db: SessionDep, principal: PrincipalDep) -> Job:
    job = _job(db, principal, job_id)
    if not principal.can_write(job.site_id):
        raise ApiError(403, "forbidden", "this key may read the job but not change it (scope 'read')")
    return job


ReadJob = Annotated[Job, Depends(readable_job)]
WriteJob = Annotated[Job, Depends(writable_job)]
