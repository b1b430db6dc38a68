"""A tiny service for the messaging tests: answers ``{ns}/test/yaw`` with the yaw of a Pose."""
import argparse
import sys

from common.model.messages import Pose
from common.runtime.service import Service
from common.runtime.zenoh_session import add_session_args


def main(argv=None):
    args = add_session_args(argparse.ArgumentParser()).parse_args(argv)
    svc = Service("pose_test", args)
    count = {"n": 0}

    def yaw(req, _q):
        count["n"] += 1
        return {"yaw": Pose.from_dict(req).yaw, "answered": count["n"]}

    svc.queryable("test/yaw", yaw, schema="pose")
    svc.run()


if __name__ == "__main__":
    sys.exit(main())
