# Every target makes (and reuses) the virtual environment it needs; nothing is installed by hand.
VENV    ?= .venv
PY      := $(VENV)/bin/python
PROFILE ?= quick
ENV     ?= nowall
SEED    ?= 0

.PHONY: venv test bench train system-deps clean

$(VENV)/.installed: pyproject.toml
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -e '.[test]'
	touch $@

$(VENV)/.bench: $(VENV)/.installed
	$(VENV)/bin/pip install --quiet -e '.[test,bench]'
	touch $@

venv: $(VENV)/.installed

# Debian libraries MuJoCo needs to render offscreen (EGL or OSMesa); a no-op once present.
system-deps:
	@bash scripts/install-system-deps.sh

test: venv system-deps
	$(PY) -m pytest -q

bench: $(VENV)/.bench system-deps
	$(PY) -m benchmarks

train: venv system-deps
	$(VENV)/bin/rig-autotune train --env $(ENV) --profile $(PROFILE) --seed $(SEED) --out runs/$(ENV)-$(PROFILE)-s$(SEED)

clean:
	rm -rf $(VENV) runs .pytest_cache
