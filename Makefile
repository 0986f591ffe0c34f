# Two commands set everything up on a fresh machine: `make demo` (the main job) and `make test`.
# Both create .venv with Python 3.12 when it is missing and install the project into it.

VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
# Python 3.12 from PATH, else from pyenv's versions folder.
PYTHON312 ?= $(shell for p in python3.12 $$HOME/.pyenv/versions/3.12*/bin/python3.12 /root/.pyenv/versions/3.12*/bin/python3.12; do \
	command -v $$p >/dev/null 2>&1 && $$p -c 'import sys; assert sys.version_info[:2] == (3, 12)' 2>/dev/null && { command -v $$p; break; }; done)

# Flags for the pipelines, e.g. make study ARGS="--training_seeds 1000 2000 3000".
ARGS ?=

.PHONY: setup test demo study lint bench clean-outputs

$(STAMP): pyproject.toml
	@if [ ! -x $(PY) ]; then \
		if [ -z "$(PYTHON312)" ]; then echo "Python 3.12 is required (lerobot 0.6.1 needs it): install python3.12 or set PYTHON312=/path/to/python3.12"; exit 1; fi; \
		echo "Creating $(VENV) with $(PYTHON312)"; $(PYTHON312) -m venv $(VENV); fi
	@bash scripts/check_system_libs.sh
	@bash scripts/check_disk_space.sh $(VENV) 8
	@# uv installs the same versions as pip about three times as fast (PyPI's torch for x86_64 is the CUDA
	@# build, ~3.5 GB of wheels, which pip fetches and unpacks one at a time). Its cache sits inside the venv,
	@# on the same disk, so the installed files are hard links into it: the install needs about the venv's
	@# size of disk, and deleting the cache afterwards leaves the venv whole. It compiles the bytecode as pip does:
	@# where PYTHONDONTWRITEBYTECODE is set (as on our machines) Python never writes it, and every process
	@# compiled torch and lerobot again (the test suite took 13 min instead of 7). pip is the fallback; it starts
	@# by deleting uv's cache, since a uv that stopped half-way (a full disk, say) leaves gigabytes of it behind.
	PIP_NO_CACHE_DIR=1 $(PY) -m pip install --quiet uv
	UV_CACHE_DIR=$(VENV)/.uv-cache UV_NATIVE_TLS=1 $(VENV)/bin/uv pip install --python $(PY) --quiet --compile-bytecode -e '.[dev]' \
		|| { echo "uv failed; installing with pip"; rm -rf $(VENV)/.uv-cache; PIP_NO_CACHE_DIR=1 $(PY) -m pip install --quiet -e '.[dev]'; }
	rm -rf $(VENV)/.uv-cache
	@bash scripts/check_video_decoder.sh $(PY)
	@touch $(STAMP)

setup: $(STAMP)

test: setup
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(PY) -m pytest -q tests

demo: setup
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(PY) -m lerobot_tairnn.demo $(ARGS)

study: setup
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(PY) -m lerobot_tairnn.study $(ARGS)

bench: setup
	for b in benchmarks/bench_*.py; do echo "== $$b"; MUJOCO_GL=$${MUJOCO_GL:-egl} $(PY) $$b || exit 1; done

lint: setup
	$(VENV)/bin/ruff check . && $(VENV)/bin/ruff format --check .
