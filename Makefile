# Flapscope: every target installs from requirements.lock into .venv first.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: venv demo test lint unit bench lock clean

venv: $(STAMP)

$(STAMP): requirements.lock pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -r requirements.lock
	$(BIN)/pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $(STAMP)

# make demo DEMO_ARGS="--port 8001 --no-wait" passes options to backend.demo.
DEMO_ARGS ?=

demo: venv
	$(BIN)/python -m backend.demo $(DEMO_ARGS)

lint: venv
	$(BIN)/ruff check flapscope backend workers tests bench migrations
	$(BIN)/mypy flapscope

# The suite in this one process by default. TEST_WORKERS=2 spreads it over two (pytest-xdist;
# tests/conftest.py groups the tests that share a platform or a rendered campaign), but on two
# cores it is no faster: the tests run their own API, workers and pools, and each process
# renders its own session fixtures (measured: 1314 s on two against 1415 s on one, and the
# two-process run reported 906 of its 1028 tests, so it is not the default until that is
# understood).
TEST_WORKERS ?= 0

test: lint
	$(BIN)/python -m pytest $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadgroup)

bench: venv
	$(BIN)/python -m bench

# Re-resolve the pinned versions from the ranges in pyproject.toml.
lock:
	rm -rf /tmp/flapscope-lock && $(PYTHON) -m venv /tmp/flapscope-lock
	/tmp/flapscope-lock/bin/pip install --quiet -e '.[dev]' setuptools wheel
	/tmp/flapscope-lock/bin/pip freeze --exclude-editable --all | grep -v '^pip==' > requirements.lock.new
	{ sed -n '1,3p' requirements.lock; cat requirements.lock.new; } > requirements.lock.tmp
	mv requirements.lock.tmp requirements.lock && rm requirements.lock.new

clean:
	rm -rf $(VENV) var .pytest_cache .mypy_cache .ruff_cache
