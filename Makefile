# teleskill: two commands on a fresh machine.
#   make demo   the main job (simulated operator -> HSN training -> conservative shared autonomy -> report)
#   make test   ruff + the whole test suite
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.teleskill-installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: demo test lint venv system-deps browser-deps bench clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	@# CPU build of torch first (this machine serves it from local disk); the project's torch range
	@# is satisfied by it, so the next line never pulls a multi-GB CUDA build.
	$(PY) -m pip install -q "torch==2.13.0"
	@# cluster: Ray, for `--backend ray` and its tests (a local Ray runtime of 2 CPUs)
	$(PY) -m pip install -q -e ".[dev,cluster]"
	@touch $(STAMP)

venv: system-deps $(STAMP)

# Headless rendering needs Mesa's EGL (llvmpipe); install it through apt-get only when missing.
system-deps:
	@if ! ldconfig -p | grep -q "libEGL.so.1" || ! ls /usr/lib/x86_64-linux-gnu/dri/swrast_dri.so /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1; then \
		echo "installing Mesa EGL (headless rendering) through apt-get"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libgl1-mesa-dri libegl-mesa0 libosmesa6 >/dev/null; \
	fi

# The console's browser tests drive Debian's headless Chromium; install it through apt-get only when missing.
browser-deps:
	@if ! command -v chromium >/dev/null 2>&1; then \
		echo "installing chromium (console browser tests) through apt-get"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	fi

lint: venv
	$(VENV)/bin/ruff check src tests benchmarks

test: venv browser-deps
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/pytest -q

demo: venv
	$(VENV)/bin/teleskill demo $(ARGS)

bench: venv
	@for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis
