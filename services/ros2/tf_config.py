"""The gateway's TF settings (``ros2/tf`` in ``config/ros2/default.yaml``): what it reads from ``/tf`` and
``/tf_static``, how long it waits for a transform, and which sole frames it publishes."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from services.ros2.tf_buffer import DEFAULT_CACHE_S


@dataclass(frozen=True)
class TfConfig:
    """TF in (the buffer) and TF out (the robot's soles and stance under ``parent``)."""

    enabled: bool = True
    topic: str = "/tf"
    static_topic: str = "/tf_static"
    cache_s: float = DEFAULT_CACHE_S    # s of dynamic transforms kept (tf2's default)
    wait_s: float = 0.2                 # s a cloud or goal waits for the transform at its stamp
    sensor_frame: str = ""              # a world-frame cloud's sensor origin is this frame's, from TF
    publish: bool = True                # the soles and stance on /tf
    parent: str = ""                    # their parent frame ("": the world frame; or odom)
    left: str = "l_sole"
    right: str = "r_sole"
    stance: str = "base_footprint"
    rate: float = 10.0                  # Hz: the frames are sent this often (and at once when the feet move)

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> TfConfig:
        """The ``ros2/tf`` mapping; ValueError naming an unknown key or a value out of range."""
        d = dict(d or {})
        pub = d.pop("publish", None)
        pub = {"enabled": pub} if isinstance(pub, bool) else (pub or {})
        known = set(cls.__dataclass_fields__)
        kw = {k: d.pop(k) for k in list(d) if k in known}
        for k, v in dict(pub).items():
            key = "publish" if k == "enabled" else k
            if key not in known:
                raise ValueError(f"ros2/tf/publish has no setting {k!r}")
            kw[key] = v
        if d:
            raise ValueError(f"ros2/tf has no setting {sorted(d)[0]!r}")
        cfg = cls(**kw)
        if not 0 < float(cfg.cache_s) <= 3600:
            raise ValueError("ros2/tf/cache_s must be within (0, 3600] s")
        if not 0 <= float(cfg.wait_s) <= 10:
            raise ValueError("ros2/tf/wait_s must be within [0, 10] s")
        if not 0 < float(cfg.rate) <= 1000:
            raise ValueError("ros2/tf/publish/rate must be within (0, 1000] Hz")
        names = [cfg.left, cfg.right, cfg.stance]
        if cfg.publish and (not all(names) or len(set(names)) != 3):
            raise ValueError("ros2/tf/publish needs three different frame names (left, right, stance)")
        return cfg
