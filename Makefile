# The two commands of the README: `make book` and `make test`. Both create .venv on first use.
PROFILE ?= standard
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: book test venv clean-build clean-artifacts

venv: $(STAMP)

$(STAMP): requirements.txt pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] >= (3, 11), "clsafe needs Python >= 3.11, found " + sys.version.split()[0]'
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --disable-pip-version-check -q -r requirements.txt
	$(PY) -m pip install --disable-pip-version-check -q --no-deps --no-build-isolation -e .
	touch $(STAMP)

book: $(STAMP)
	$(PY) -m clsafe.book run --profile $(PROFILE)

test: $(STAMP)
	$(PY) -m pytest

clean-build:
	rm -rf build

clean-artifacts:
	rm -rf artifacts
