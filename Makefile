# Every target first runs the idempotent set-up (Debian packages when root, pinned .venv).
PY := .venv/bin/python
PYTEST := $(PY) -m pytest

.PHONY: setup test test-slow test-all test-fast demo up lock bench clean

setup:
	@bash tools/setup.sh

# The everyday suite: every tier but the slow whole-system runs (under ~10 minutes).
test: setup
	$(PYTEST) -q -m "not slow"

# Whole-system runs: the quick demo, faults injected into it, fuzzing every key, two hosts.
# The base model the demos start from is trained first (if there is none), outside the
# tests' time limits: on a slower CPU it takes most of one.
test-slow: setup
	$(PY) -m services.cli demo --quick --base-model-only
	$(PYTEST) -q -m slow

test-all: test test-slow

test-fast: setup
	$(PYTEST) -q -m "not slow and not graph and not render and not java"

demo: setup
	$(PY) -m services.cli demo

up: setup
	$(PY) -m services.cli up --scene services/sim/scenes/hook_wall.json

bench: setup
	mkdir -p bench
	for b in bus sim perception reasoning parts hanging; do $(PY) -m services.cli bench $$b --out bench/$$b.json || exit 1; done

# Regenerate requirements.lock from requirements.in (exact pins of everything installed).
lock:
	rm -rf .venv-lock && python3 -m venv .venv-lock && .venv-lock/bin/pip install -q -r requirements.in
	.venv-lock/bin/pip uninstall -q -y opencv-python
	(echo "# Frozen from requirements.in by 'make lock' (pip freeze). Every package pinned; torch exactly 2.13.0 (CPU wheel)."; \
	 .venv-lock/bin/pip freeze | sed 's/^torch==2.13.0+cpu/torch==2.13.0/') > requirements.lock
	rm -rf .venv-lock

clean:
	rm -rf .venv var runs bench
