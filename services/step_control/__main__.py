"""``python -m services.step_control``: run the step_control service."""
import sys

from services.step_control.service import main

if __name__ == "__main__":
    sys.exit(main())
