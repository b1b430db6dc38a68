"""The rule for names a client gives to things a service stores as files (a saved map, a parameter set)."""
from __future__ import annotations

from typing import Any

from common.model.errors import ErrorCode, ServiceError

MAX_NAME = 64


def safe_name(name: Any, path: str = "/name") -> str:
    """``name`` if it can be a file name inside a service's own directory, else INVALID_REQUEST.

    A name is a non-empty string of at most 64 characters with no ``/`` or ``\\``, no ``..``, no NUL or other
    control character, and not starting with ``.``; so it can never leave the directory it is joined to."""
    if not isinstance(name, str):
        raise ServiceError(ErrorCode.INVALID_REQUEST, "a name must be a string", path)
    shown = repr(name[:40]) + ("..." if len(name) > 40 else "")
    if not name:
        reason = "is empty"
    elif len(name) > MAX_NAME:
        reason = f"is longer than {MAX_NAME} characters"
    elif "/" in name or "\\" in name:
        reason = "contains a path separator"
    elif ".." in name:
        reason = "contains '..'"
    elif any(ord(ch) < 32 or ord(ch) == 127 for ch in name):
        reason = "contains NUL or another control character"
    elif name.startswith("."):
        reason = "starts with '.'"
    else:
        return name
    raise ServiceError(ErrorCode.INVALID_REQUEST, f"name {shown} {reason}", path)
