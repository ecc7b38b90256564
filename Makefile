# Two commands set everything up: `make demo` and `make test`.
# Both create or reuse .venv and install the project (and, as root, its Debian packages).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DEB_PACKAGES := libllvm19 libusb-1.0-0

.PHONY: all venv sysdeps test demo lint bench clean

all: test

sysdeps:
	@bash tools/sysdeps.sh $(DEB_PACKAGES)

$(STAMP): pyproject.toml tools/sysdeps.sh
	@$(MAKE) --no-print-directory sysdeps
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# torch and torchvision are installed as one pinned pair first (they must import together).
	$(PY) -m pip install -q "torch==2.14.1" "torchvision==0.29.1"
	$(PY) -m pip install -q -e ".[dev]"
	@touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	$(PY) -m ruff check plantbench baselines tests benchmarks
	$(PY) -m pytest -q tests

demo: $(STAMP)
	$(VENV)/bin/plantbench demo demo-out

lint: $(STAMP)
	$(PY) -m ruff check plantbench baselines tests benchmarks

bench: $(STAMP)
	$(PY) benchmarks/run_all.py

clean:
	rm -rf $(VENV) demo-out
