"""The terrain service's files: its durable map and the maps saved under a name, all in its state directory.

The durable map (``map.fmap``, or the operator's ``--map-file``) is written periodically and on stop, atomically
(common.runtime.durable), and read at start, so a restarted service keeps its map id and versions. Named maps live
in ``maps/NAME.fmap``; a client gives only the name (common.runtime.names.safe_name), never a path.

A map file is ``FSTMAP1\\n`` followed by one zstd frame of the msgpack of ``ElevationMap.to_dict()``: lossless,
and a few MB for a full 16 x 12 m map at 2 cm. Older ``.npz`` map files are still read.
"""
from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import zstandard

from common.model import codec
from common.model.errors import ErrorCode, ServiceError
from common.runtime.durable import write_atomic
from common.runtime.names import safe_name
from common.terrain.terrain_map import ElevationMap

MAGIC = b"FSTMAP1\n"
MAX_MAP_BYTES = 2 * 1024 ** 3  # the largest decompressed map file this service reads
SUFFIX = ".fmap"
_NPZ_LAYERS = ("height", "normal", "variance", "stamp", "tile_versions")


def encode_map(m: ElevationMap) -> bytes:
    """The bytes of a map file (lossless)."""
    return MAGIC + zstandard.ZstdCompressor(level=1).compress(codec.encode(m.to_dict()))


def decode_map(data: bytes) -> ElevationMap:
    """The map in a map file's bytes; ValueError if they are not one."""
    if data[:len(MAGIC)] == MAGIC:
        try:
            raw = zstandard.ZstdDecompressor().decompress(data[len(MAGIC):], max_output_size=MAX_MAP_BYTES)
        except zstandard.ZstdError as e:
            raise ValueError(f"corrupt map file: {e}") from None
        obj, _ = codec.decode(raw, codec.ENCODING_MSGPACK)
        return ElevationMap.from_dict(obj)
    if data[:2] == b"PK":
        return _decode_npz(data)
    raise ValueError("not a terrain map file")


def _decode_npz(data: bytes) -> ElevationMap:
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        meta, _ = codec.decode(z["meta"].tobytes(), codec.ENCODING_JSON)
        for k in _NPZ_LAYERS:
            meta[k] = np.array(z[k])
    return ElevationMap.from_dict(meta)


def save_map(m: ElevationMap, path: str | os.PathLike) -> None:
    """Write a map file durably: temp file, fsync, rename, fsync of the directory."""
    write_atomic(path, encode_map(m))


def load_map(path: str | os.PathLike) -> ElevationMap:
    """Read a map file (FileNotFoundError if there is none, ValueError if it is not a map)."""
    return decode_map(Path(path).read_bytes())


class MapStore:
    """Where the service keeps its maps: ``state_dir/map.fmap`` (or ``map_file``) and ``state_dir/maps/``."""

    def __init__(self, state_dir: str | os.PathLike, map_file: str | os.PathLike | None = None):
        self.state_dir = Path(state_dir)
        self.durable_path = Path(map_file) if map_file else self.state_dir / f"map{SUFFIX}"

    def named_path(self, name: object) -> Path:
        """The file of a map saved under ``name`` (INVALID_REQUEST for a name that is not a plain name)."""
        return self.state_dir / "maps" / f"{safe_name(name)}{SUFFIX}"

    def save_durable(self, m: ElevationMap) -> None:
        save_map(m, self.durable_path)

    def saved_at(self, path: Path | None = None) -> float | None:
        """When the durable map (or ``path``) was last saved or confirmed by a running service (its mtime)."""
        try:
            return (path or self.durable_path).stat().st_mtime
        except FileNotFoundError:
            return None

    def confirm_durable(self) -> None:
        """Say the durable map is still the running service's map (unchanged since its save): bumps ``saved_at``,
        so a restart right after a quiet hour still counts as a restart, not a cold start."""
        try:
            os.utime(self.durable_path)
        except FileNotFoundError:
            pass

    def keep_as_snapshot(self, name: str) -> Path:
        """Move the durable map to ``maps/NAME`` (replacing an older one of that name), atomically."""
        path = self.named_path(name)
        path.parent.mkdir(parents=True, exist_ok=True)
        os.replace(self.durable_path, path)
        return path

    def load_durable(self) -> ElevationMap | None:
        """The map saved by the last run, or None when there is none."""
        try:
            return load_map(self.durable_path)
        except FileNotFoundError:
            return None

    def save_named(self, m: ElevationMap, name: object) -> str:
        path = self.named_path(name)
        save_map(m, path)
        return path.stem

    def load_named(self, name: object) -> ElevationMap:
        path = self.named_path(name)
        try:
            return load_map(path)
        except FileNotFoundError:
            raise ServiceError(ErrorCode.NOT_FOUND, f"no map saved as {path.stem!r}", "/name") from None
        except (ValueError, KeyError) as e:
            raise ServiceError(ErrorCode.INVALID_TERRAIN_MODEL, f"map {path.stem!r} is unreadable: {e}",
                               "/name") from None

    def names(self) -> list[str]:
        """The names of the saved maps."""
        d = self.state_dir / "maps"
        return sorted(p.stem for p in d.glob(f"*{SUFFIX}")) if d.is_dir() else []
