# Every target sets itself up on a fresh machine: the venv is (re)built only
# when pyproject.toml is newer than the install stamp.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench paper fuzz fleet-demo clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# the whole chain on loopback: sim-vehicle (AS500) + gcs-bridge run + a scripted GCS streaming eq. (27)
demo: $(STAMP)
	MPLBACKEND=Agg $(PY) tools/demo.py --duration 60 --out out/demo

# a zenoh router, three simulator + bridge pairs driven over zenoh, and the live fleet view
fleet-demo: $(STAMP)
	$(PY) tools/fleet_demo.py --duration 30 $(if $(SECURE),--secure) $(if $(MTLS),--secure --mtls)

# the paper's Section 4 reproduced offline (figures, tables, time series)
paper: $(STAMP)
	MPLBACKEND=Agg $(VENV)/bin/gcs-bridge paper --out out/paper

# lint and type checks first (seconds), then the suite on two workers
test: lint
	MPLBACKEND=Agg $(PY) -m pytest -n 2 --dist loadgroup

# 10^6 hostile MAVLink datagrams at a running bridge (the suite runs 10^4)
fuzz: $(STAMP)
	$(PY) tools/fuzz_mavlink.py --frames 1000000

bench: $(STAMP)
	MPLBACKEND=Agg $(PY) tools/bench.py

clean:
	rm -rf $(VENV) out .pytest_cache

# ruff (rules in pyproject.toml) and mypy --strict over gcs_bridge, protocols, sim_vehicle
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy
