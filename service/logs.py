"""Structured logs: one event per line, key=value pairs (STYLE.md)."""

from __future__ import annotations

import logging
import sys

FORMAT = "%(asctime)s level=%(levelname)s logger=%(name)s %(message)s"


def log_event(event: str, **fields: object) -> str:
    """`event=<event> k=v ...`; values with spaces are quoted."""
    parts = [f"event={event}"]
    for key, value in fields.items():
        text = str(value)
        parts.append(f"{key}={text!r}" if (" " in text or "=" in text or not text) else f"{key}={text}")
    return " ".join(parts)


def configure_logging(level: int = logging.INFO) -> None:
    """Log lines to stderr (once per process)."""
    root = logging.getLogger("scar3d")
    if root.handlers:
        return
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(FORMAT))
    root.addHandler(handler)
    root.setLevel(level)
    root.propagate = False
