"""Answers made of stored files."""

from __future__ import annotations

from fastapi import Response
from fastapi.responses import FileResponse, StreamingResponse

from service.storage import Storage


def stored_file(
    storage: Storage, key: str, media_type: str, headers: dict[str, str] | None = None
) -> Response:
    """The file at `key`: sent from disk when the store is a local folder, else streamed from it."""
    local = storage.local_path(key)
    if local is not None:
        return FileResponse(local, media_type=media_type, headers=headers)
    return StreamingResponse(storage.iter_bytes(key), media_type=media_type, headers=headers)
