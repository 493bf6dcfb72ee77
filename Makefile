# Set-up and everyday commands. `make serve` and `make test` work on a fresh clone.
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DRL    := $(VENV)/.installed-drl
PYTHON ?= python3

.PHONY: install drl serve test bench lint browser postgres clean

install: $(STAMP)

# Re-install when the project file changes or a package appears (editable installs map packages).
$(STAMP): pyproject.toml $(wildcard */__init__.py)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	$(PY) -m agents.kernel  # compile the training kernel once, into numba's cache
	touch $(STAMP)

# The optional deep-RL extra (JAX CPU, optax, gymnasium, highway-env): `corridor reproduce
# highway` and tests/agents/deep; with Dask's distributed for its --dask runs. Not needed to
# serve a study.
drl: $(DRL)

$(DRL): $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,drl,cluster]'
	touch $(DRL)

# Migrates ./corridor.sqlite, makes a study of the default protocol (shipped opponents) if there
# is none, prints the experimenter and participant links, and serves on 127.0.0.1:8000.
serve: install
	$(VENV)/bin/corridor serve

# Debian's Chromium drives the browser tests (Playwright cannot download its own here).
browser:
	@command -v chromium >/dev/null 2>&1 || \
		{ apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; }

# Debian's PostgreSQL: the tests start a throwaway server of it (tests/postgres.py).
postgres:
	@ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || command -v initdb >/dev/null 2>&1 || \
		{ apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql; }

# One pytest process per core (at most 4), each test file whole in one of them: a file's module
# fixtures are built once, and most tests wait on real clocks, servers and browsers. The files
# go out in the order tests/conftest.py gives them: those with slow tests first.
test: drl browser postgres
	$(PY) -m pytest -n auto --maxprocesses 4 --dist loadfile --no-loadscope-reorder

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

bench: install
	$(PY) benchmarks/run_all.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
