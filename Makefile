# The two commands of the README: `make book` and `make test`. Both create .venv on first use.
PROFILE ?= standard
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: book test mutation venv clean-build clean-artifacts

venv: $(STAMP)

$(STAMP): requirements.txt pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] >= (3, 11), "clsafe needs Python >= 3.11, found " + sys.version.split()[0]'
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --disable-pip-version-check -q -r requirements.txt
	$(PY) -m pip install --disable-pip-version-check -q --no-deps --no-build-isolation -e .
	touch $(STAMP)

# The grid first, on the local process pool (both cores busy), then the chapters read what it built.
# EXECUTOR= (empty) lets the chapters build what they miss themselves, one stage after another.
EXECUTOR ?= local
book: $(STAMP)
	$(PY) -m clsafe.book run --profile $(PROFILE) $(if $(EXECUTOR),--executor $(EXECUTOR))

# The browser tests need Debian's chromium + chromium-driver: installed when missing and possible (root + apt),
# otherwise one line says what to install. PYTEST_ARGS='-m "not browser"' runs everything else without them.
PYTEST_ARGS ?=
test: $(STAMP)
ifeq ($(findstring not browser,$(PYTEST_ARGS)),)
	@sh .ci/browser-deps
endif
	$(PY) -m pytest $(PYTEST_ARGS)

# Mutation testing, not part of CI: mutmut on the core of each stage, score per module.
# CPU-heavy: one worker, a hard limit (MUTATION_TIMEOUT seconds, default 5400).
mutation: $(STAMP)
	PY=$(PY) bash .ci/mutation

clean-build:
	rm -rf build

clean-artifacts:
	rm -rf artifacts
