# The two set-up commands of the README: `make demo` and `make test` (each does all the set-up first).
.PHONY: setup demo test lint bench clean

setup:
	./scripts/setup.sh

demo: setup
	.venv/bin/footstep demo --scenario mixed --rerun save demo.rrd

test: setup
	.venv/bin/python -m pytest -q -n 3 --dist loadscope -m "not serial"
	.venv/bin/python -m pytest -q -m serial

lint: setup
	.venv/bin/ruff check .

bench: setup
	.venv/bin/python benchmarks/terrain.py
	.venv/bin/python benchmarks/planning.py
	.venv/bin/python benchmarks/services.py

clean:
	rm -rf .venv var demo.rrd
