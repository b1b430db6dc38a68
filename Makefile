# The two set-up commands of the README: `make demo` and `make test` (each does all the set-up first).
.PHONY: setup demo test lint interop bench clean

setup:
	./scripts/setup.sh

demo: setup
	.venv/bin/footstep demo --scenario mixed --rerun save demo.rrd

# The serial pass collects only the files that name the marker (tests/conftest.py refuses a serial test marked
# any other way): collecting the whole suite again to run 13 tests took 16 s of its 85.
SERIAL_FILES = $(shell grep -rlE 'pytest\.mark\.serial' tests --include='test_*.py')

# Bytecode on for the tests even where the environment turns it off: each of the four pytest processes and every
# service a test starts would otherwise compile the same modules again (about 15 s of the suite).
test: setup
	PYTHONDONTWRITEBYTECODE= .venv/bin/python -m pytest -q -n 3 --dist loadscope -m "not serial"
	PYTHONDONTWRITEBYTECODE= .venv/bin/python -m pytest -q -m serial $(SERIAL_FILES)

lint: setup
	.venv/bin/ruff check .

# The gateway against pyzeros, an rmw_zenoh implementation nobody here wrote (TF in and out, NavigateToPose):
# outside `make test`, which they would slow by a minute or two.
interop: setup
	./scripts/setup_interop.sh
	FOOTSTEP_PYZEROS_PYTHON=$(CURDIR)/.venv-interop/bin/python .venv/bin/python -m pytest -q -rs \
		tests/ros2/test_tf_interop.py tests/ros2/test_navigate_interop.py

bench: setup
	.venv/bin/python benchmarks/terrain.py
	.venv/bin/python benchmarks/planning.py
	.venv/bin/python benchmarks/services.py

clean:
	rm -rf .venv .venv-interop var demo.rrd
