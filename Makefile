# Every target sets itself up on a fresh machine: the venv is (re)built only
# when pyproject.toml is newer than the install stamp.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test test-identification lint bench paper fuzz fleet-demo clean bytecode

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	# MAVProxy for the client tests, headless: its declared vtk/opencv/matplotlib GUI stack is ~1 GB
	$(PY) -m pip install --quiet --no-deps MAVProxy==1.8.75
	touch $(STAMP)

# the packages' bytecode (the generated MAVLink dialect alone is 2 MB of source), compiled once here so that
# a process start does not compile them again (Python writes no bytecode where PYTHONDONTWRITEBYTECODE is
# set); skips what is current
bytecode: $(STAMP)
	$(PY) -m compileall -q gcs_bridge protocols sim_vehicle

# the whole chain on loopback: sim-vehicle (AS500) + gcs-bridge run + a scripted GCS streaming eq. (27)
demo: bytecode
	MPLBACKEND=Agg $(PY) tools/demo.py --duration 60 --out out/demo

# a zenoh router, three simulator + bridge pairs driven over zenoh, and the live fleet view
fleet-demo: bytecode
	$(PY) tools/fleet_demo.py --duration 30 $(if $(SECURE),--secure) $(if $(MTLS),--secure --mtls)

# the paper's Section 4 reproduced offline (figures, tables, time series)
paper: bytecode
	MPLBACKEND=Agg $(VENV)/bin/gcs-bridge paper --out out/paper

# lint and type checks first (seconds), then the suite on two workers
test: lint
	MPLBACKEND=Agg $(PY) -m pytest -n 2 --dist loadgroup

# the process tests of docs/your-own-vehicle.md alone (they are in `make test` too), sharing one excitation
# flight: excite -> identify, and on to tune -> run
test-identification: bytecode
	MPLBACKEND=Agg $(PY) -m pytest -m identification_chain tests/test_identification_chain.py tests/test_walkthrough.py

# 10^6 hostile MAVLink datagrams at a running bridge (the suite runs 10^4)
fuzz: bytecode
	$(PY) tools/fuzz_mavlink.py --frames 1000000

bench: bytecode
	MPLBACKEND=Agg $(PY) tools/bench.py $(if $(INSTRUCTIONS),--instructions)

clean:
	rm -rf $(VENV) out .pytest_cache

# ruff (rules in pyproject.toml) and mypy --strict over gcs_bridge, protocols, sim_vehicle
lint: bytecode
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy
