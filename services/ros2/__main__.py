"""``python -m services.ros2`` / ``footstep service ros2``: run the ROS 2 gateway."""
import sys

try:
    from services.ros2.service import main
except ImportError as e:  # rosbags / xxhash are the [ros2] extra
    sys.exit(f"footstep service ros2 needs the ROS 2 extra: pip install 'footstep-planning[ros2]' ({e})")

if __name__ == "__main__":
    sys.exit(main())
