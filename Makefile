# dexter-drake: two commands on a fresh machine.
#   make demo   runs the main job (writes out/)
#   make test   runs the test suite
#   make bench  runs the benchmarks (writes bench/results/*.json and prints a table)
# Each target bootstraps .venv from pyproject.toml and installs the Debian packages it
# needs (graphviz for `dot`; EGL/Mesa for headless camera rendering; chromium to check
# a Meshcat recording as a browser draws it) when missing.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
SYSTEM_PACKAGES := graphviz libegl1 libegl-mesa0 libgl1-mesa-dri libglib2.0-0 chromium
JOBS ?= 2
# setuptools prints an information-only notice ("Editable installation.") on every
# editable install of a package-dir layout; it is not a warning about this project.
PIP_QUIET := PYTHONWARNINGS="ignore:Editable installation"

export DRAKE_ALLOW_NETWORK := meshcat
export MPLBACKEND := Agg

.PHONY: all demo test bench system-deps venv venv-check clean

all: test

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PIP_QUIET) $(PY) -m pip install --quiet -e ".[test,notebook,gym,cluster]"
	@touch $(STAMP)

venv: $(STAMP)

# An editable install remembers the folder it was made from: a .venv copied or
# kept from another checkout would import that checkout's code (from any other
# working directory: the check runs from /). Reinstall then.
venv-check: $(STAMP)
	@cd / && $(CURDIR)/$(PY) -c "import dexter_drake, pathlib, sys; sys.exit(pathlib.Path(dexter_drake.__file__).resolve().parent != pathlib.Path('$(CURDIR)/dexter_drake').resolve())" \
	  || { echo ".venv imports dexter_drake from another folder: reinstalling it from $(CURDIR)"; \
	       $(PIP_QUIET) $(CURDIR)/$(PY) -m pip install --quiet --no-deps -e $(CURDIR); }

system-deps:
	@missing=""; \
	for p in $(SYSTEM_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  SUDO=""; [ "$$(id -u)" -eq 0 ] || SUDO=sudo; \
	  $$SUDO apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-install-recommends $$missing; \
	fi

# Two pytest workers (pytest-xdist), one per core of the CI machine; a test file stays on one
# worker (--dist loadfile), so module fixtures such as the claims run are computed once.
TEST_WORKERS ?= 2

test: system-deps venv-check
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

DEMO_MODE ?= paper
CLI := $(PY) -m dexter_drake.app.cli

demo: system-deps venv-check
	$(CLI) view station --duration 3 --rate 0 --record out/station.html --images out
	$(CLI) graph station --out out/station.svg --depth 1
	$(CLI) reproduce --experiment all --mode $(DEMO_MODE) --trials 25 --actions 100 --jobs $(JOBS) --out out

bench: system-deps venv-check
	$(PY) -m bench.run

clean:
	rm -rf out bench/results .pytest_cache
