"""Error codes shared by every service (the original's ErrorStatus codes) and the exception that carries them."""
from __future__ import annotations

from enum import Enum
from typing import Any


class ErrorCode(str, Enum):
    """Machine-readable error codes of error replies and failed results."""

    INVALID_REQUEST = "INVALID_REQUEST"
    NO_SOLUTION = "NO_SOLUTION"
    INVALID_START = "INVALID_START"
    INVALID_GOAL = "INVALID_GOAL"
    INVALID_TERRAIN_MODEL = "INVALID_TERRAIN_MODEL"
    INVALID_STEP = "INVALID_STEP"
    INCONSISTENT_STEP_PLAN = "INCONSISTENT_STEP_PLAN"
    INVALID_PARAMETERS = "INVALID_PARAMETERS"
    NO_PLUGIN_AVAILABLE = "NO_PLUGIN_AVAILABLE"
    TIMEOUT = "TIMEOUT"
    CANCELLED = "CANCELLED"
    BUSY = "BUSY"
    NOT_FOUND = "NOT_FOUND"
    CONFLICT = "CONFLICT"
    INTERNAL = "INTERNAL"


#: The longest message an error carries; longer ones (which could quote a client's payload) are cut.
MAX_MESSAGE = 200


def _clip(text: str, limit: int) -> str:
    return text if len(text) <= limit else f"{text[:limit]}… ({len(text) - limit} more characters)"


class ServiceError(Exception):
    """An error that becomes an error reply ``{"error": {"code", "message", "path"}}``.

    Message and path are cut to ``MAX_MESSAGE`` characters, so no reply echoes more than that of its input.
    One made from a received reply (``from_dict``) keeps that reply as ``reply``, for what it carries beside the
    error (a failed plan's partial plan, say).
    """

    def __init__(self, code: ErrorCode | str, message: str, path: str | None = None):
        message = _clip(str(message), MAX_MESSAGE)
        path = None if path is None else _clip(str(path), MAX_MESSAGE)
        super().__init__(message)
        self.code = ErrorCode(code) if not isinstance(code, ErrorCode) else code
        self.message = message
        self.path = path
        self.reply: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        err: dict[str, Any] = {"code": self.code.value, "message": self.message}
        if self.path is not None:
            err["path"] = self.path
        return {"error": err}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ServiceError:
        e = d.get("error", d)
        code = e.get("code", "INTERNAL")
        try:
            code = ErrorCode(code)
        except ValueError:
            code = ErrorCode.INTERNAL
        err = cls(code, str(e.get("message", "")), e.get("path"))
        err.reply = d
        return err

    def __str__(self) -> str:
        where = f" (at {self.path})" if self.path else ""
        return f"{self.code.value}: {self.message}{where}"
