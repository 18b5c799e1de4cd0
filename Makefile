# Quick start: `make demo` (plan the T3 jump, then jump the pit in MuJoCo: out/demo), `make test`.
# Both create .venv with python3.11 (else python3) if it is missing and install
# the package with its dev extras; the install is redone only when
# pyproject.toml changes (stamp file inside .venv, so deleting .venv resets it).
#
# Tests: `make test` is the fast suite (every test not marked `slow`, 12
# minutes on 2 cores of the slower AMD EPYC); `make test-slow` the slow ones
# (long closed loops, full plan solves, MJX compilations); `make test-all` both
# in one run. CI (.ci/run) runs `test` and `test-slow`.

PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV := .venv
VENV_PY := $(VENV)/bin/python
STAMP := $(VENV)/.install.stamp

# Test processes (pytest-xdist): most tests are one-threaded solves and
# compilations, so one process per core shortens the suites on 2 cores
# (measured: fast 15:50 -> 9:47, slow 57:40 -> 34:20; TEST_JOBS=0: one process). Work stealing keeps both busy past
# the slow suite's longest tests; --durations lists the slowest.
TEST_JOBS ?= 2

# pytest on a selection; one that holds no test (pytest's exit status 5, e.g.
# a renamed marker) fails with a message instead of passing unnoticed.
define pytest
	$(VENV_PY) -m pytest -q -n $(TEST_JOBS) --dist worksteal --durations=20 $(1) || { status=$$?; [ $$status -ne 5 ] || \
	  echo "error: pytest $(1) selected no tests (exit status 5)" >&2; exit $$status; }
endef

.PHONY: demo test test-slow test-all install clean

demo: $(STAMP)
	$(VENV_PY) scripts/demo.py

test: $(STAMP)
	$(call pytest,-m "not slow")

test-slow: $(STAMP)
	$(call pytest,-m slow)

test-all: $(STAMP)
	$(call pytest,)

install: $(STAMP)

$(VENV_PY):
	@test -n "$(PYTHON)" || { echo "error: need python3.11 or python3 on PATH" >&2; exit 1; }
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(VENV_PY)
	$(VENV_PY) -m pip install -e '.[dev]'
	touch $@

clean:
	rm -rf out
