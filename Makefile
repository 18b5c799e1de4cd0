# Quick start: `make demo` (simulate the pit scenario into out/demo), `make test`.
# Both create .venv with python3.11 (else python3) if it is missing and install
# the package with its dev extras; the install is redone only when
# pyproject.toml changes (stamp file inside .venv, so deleting .venv resets it).

PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV := .venv
VENV_PY := $(VENV)/bin/python
STAMP := $(VENV)/.install.stamp

.PHONY: demo test install clean

demo: $(STAMP)
	$(VENV_PY) scripts/demo.py

test: $(STAMP)
	$(VENV_PY) -m pytest -q

install: $(STAMP)

$(VENV_PY):
	@test -n "$(PYTHON)" || { echo "error: need python3.11 or python3 on PATH" >&2; exit 1; }
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(VENV_PY)
	$(VENV_PY) -m pip install -e '.[dev]'
	touch $@

clean:
	rm -rf out
