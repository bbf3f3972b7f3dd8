"""RFC 9457 problem+json errors with a stable `type` per kind of error."""

from __future__ import annotations

import errno
import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DBAPIError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect

from service.logs import log_event

PROBLEM_BASE = "urn:scar3d:problem:"
MEDIA_TYPE = "application/problem+json"

log = logging.getLogger("scar3d.api")

_STATUS_TYPES = {
    400: "bad-request",
    401: "unauthorized",
    403: "forbidden",
    404: "not-found",
    405: "method-not-allowed",
    409: "conflict",
    413: "payload-too-large",
    415: "unsupported-media-type",
    422: "validation-error",
    429: "too-many-requests",
    503: "unavailable",
    507: "storage-full",
}

DATABASE_RETRY_AFTER_S = 5
"""Retry-After of the 503 answered while the database cannot be reached."""


def _unavailable_errors() -> tuple[type[BaseException], ...]:
    """DB-API errors that mean the database is unreachable or restarting (not a bad statement)."""
    import sqlite3

    found: list[type[BaseException]] = [sqlite3.OperationalError]
    try:
        import psycopg

        found += [psycopg.OperationalError, psycopg.InterfaceError]
    except ImportError:
        pass
    return tuple(found)


_UNAVAILABLE = _unavailable_errors()


def database_unavailable(exc: DBAPIError) -> bool:
    """The error says the database is unreachable (answered 503), not that a statement was bad."""
    return bool(exc.connection_invalidated or isinstance(exc.orig, _UNAVAILABLE))


class ApiError(Exception):
    """An error a client can act on: HTTP status, stable problem type, a message saying what to do."""

    def __init__(self, status: int, type_: str, detail: str, title: str | None = None,
                 headers: dict[str, str] | None = None, **extra: object) -> None:  # fmt: skip
        super().__init__(detail)
        self.status, self.type, self.detail = status, type_, detail
        self.title = title or type_.replace("-", " ").capitalize()
        self.headers = headers or {}
        self.extra = extra


def problem(status: int, type_: str, detail: str, title: str | None = None, instance: str | None = None,
            headers: dict[str, str] | None = None, **extra: object) -> JSONResponse:  # fmt: skip
    body = {"type": PROBLEM_BASE + type_, "title": title or type_.replace("-", " ").capitalize(),
            "status": status, "detail": detail, **extra}  # fmt: skip
    if instance:
        body["instance"] = instance
    return JSONResponse(body, status_code=status, media_type=MEDIA_TYPE, headers=headers)


def install(app: FastAPI) -> None:
    """Every error the app returns, its own or the framework's, as problem+json."""

    @app.exception_handler(ApiError)
    async def _api_error(request: Request, exc: ApiError) -> JSONResponse:
        return problem(
            exc.status, exc.type, exc.detail, exc.title, request.url.path, exc.headers, **exc.extra
        )

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        if isinstance(exc.__cause__, ClientDisconnect):  # FastAPI wraps it while reading a form
            return await _disconnected(request, exc.__cause__)
        type_ = _STATUS_TYPES.get(exc.status_code, "http-error")
        return problem(exc.status_code, type_, str(exc.detail), None, request.url.path,
                       dict(exc.headers or {}))  # fmt: skip

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [{"loc": list(e.get("loc", ())), "msg": str(e.get("msg", ""))} for e in exc.errors()]
        first = errors[0] if errors else {"loc": [], "msg": "invalid request"}
        detail = f"{'.'.join(map(str, first['loc']))}: {first['msg']}"
        return problem(422, "validation-error", detail, "Invalid request", request.url.path, errors=errors)

    @app.exception_handler(DBAPIError)
    async def _database(request: Request, exc: DBAPIError) -> JSONResponse:
        if not database_unavailable(exc):
            return await _unexpected(request, exc)
        log.warning(log_event("database_unavailable", path=request.url.path, error=type(exc.orig).__name__))
        return problem(503, "database-unavailable", "the database cannot be reached right now; nothing was "
                       "changed by this request: retry it later", "Service unavailable", request.url.path,
                       {"Retry-After": str(DATABASE_RETRY_AFTER_S)})  # fmt: skip

    @app.exception_handler(OSError)
    async def _os_error(request: Request, exc: OSError) -> JSONResponse:
        if exc.errno != errno.ENOSPC:
            return await _unexpected(request, exc)
        log.error(log_event("storage_full", path=request.url.path))
        return problem(507, "storage-full", "the server's storage is full; nothing was stored for this "
                       "request and earlier data is intact: retry after the operator has freed space",
                       "Insufficient storage", request.url.path)  # fmt: skip

    @app.exception_handler(ClientDisconnect)
    async def _disconnected(request: Request, exc: ClientDisconnect) -> JSONResponse:
        log.info(log_event("client_disconnected", path=request.url.path))
        return problem(400, "client-disconnected", "the client went away before the request was complete",
                       None, request.url.path)  # fmt: skip

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        log.exception(log_event("unhandled_error", path=request.url.path, error=type(exc).__name__))
        return problem(500, "internal-error", "the server failed to handle this request; it has been logged",
                       "Internal error", request.url.path)  # fmt: skip
