"""The terrain service's request and reply helpers: reading the fields of its request messages (sensor heading,
query positions, request schemas) and shaping its replies (plain lists, restore records with their age, the
known-cell count)."""
from __future__ import annotations

import time
from typing import Any

import numpy as np
from jsonschema import Draft202012Validator

from common.model import codec
from common.model.errors import ErrorCode, ServiceError
from common.model.schemas import _registry
from common.terrain.terrain_map import ElevationMap
from services.terrain.pipeline import PointCloudError

MAX_QUERY_POSITIONS = 100_000


def request_validator(defname: str) -> Draft202012Validator:
    """A validator of one request of ``schemas/terrain_query.json`` (its ``$defs`` entry `defname`)."""
    return Draft202012Validator({"$ref": f"terrain_query.json#/$defs/{defname}"}, registry=_registry())


def known_cells(m: ElevationMap) -> int:
    """How many cells of the map have a height."""
    return int(np.count_nonzero(np.isfinite(m.height)))


def aged(record: dict[str, Any] | None) -> dict[str, Any] | None:
    """A restore record with its age now (``age_s``: how old the data it brought back is)."""
    if record is None:
        return None
    return {**record, "age_s": round(max(0.0, time.time() - float(record["saved_at"])), 3)}


def heading(msg: dict) -> float | None:
    """The sensor's yaw from the message's optional orientation quaternion [qx, qy, qz, qw]."""
    q = msg.get("orientation")
    if q is None:
        return None
    qx, qy, qz, qw = (float(v) for v in q)
    if qx * qx + qy * qy + qz * qz + qw * qw < 1e-12:
        raise PointCloudError("orientation must be a non-zero quaternion")
    return float(np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz)))


def positions(v: Any) -> np.ndarray:
    """A query's positions as (N, 2) or (N, 3) float64, refused (INVALID_REQUEST) when malformed, too many or far off."""
    a = codec.unpack_array(v, name="positions") if isinstance(v, dict) else np.asarray(v, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise ServiceError(ErrorCode.INVALID_REQUEST, f"positions must have shape (N, 2) or (N, 3), got {list(a.shape)}",
                           "/positions")
    if a.shape[0] > MAX_QUERY_POSITIONS:
        raise ServiceError(ErrorCode.INVALID_REQUEST, f"at most {MAX_QUERY_POSITIONS} positions per query", "/positions")
    a = np.asarray(a, np.float64)
    if not np.isfinite(a).all():
        raise ServiceError(ErrorCode.INVALID_REQUEST, "positions must be finite", "/positions")
    if a.size and np.abs(a).max() > 1e6:
        raise ServiceError(ErrorCode.INVALID_REQUEST, "positions must be within 1e6 m of the origin", "/positions")
    return a


def listify(o: Any) -> Any:
    """A reply with its arrays as nested lists (the query's ``format: list``)."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, dict):
        return {k: listify(v) for k, v in o.items()}
    return o
