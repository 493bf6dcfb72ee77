# Set-up and everyday commands. `make serve` and `make test` work on a fresh clone.
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DRL    := $(VENV)/.installed-drl
ROBOT  := $(VENV)/.installed-robot
# The versions the suite passed with (tools/lock.py); `make lock` rewrites it from .venv.
LOCK   := requirements.lock
PYTHON ?= python3
# uv installs the locked packages: a fresh .venv in ~20 s where pip took ~85 s (the three
# installs below; both byte-compile what they install). A tool of the install, not a dependency
# of the project, so pinned here. Where uv cannot reach the registry (it does not read pip's
# configuration), pip installs the same, more slowly.
UV_VERSION := 0.13.15
UV     := $(VENV)/bin/uv
comma  := ,
define locked
	$(UV) pip install --quiet --compile-bytecode --python $(PY) -c $(LOCK) -e '$(1)' || \
		$(PY) -m pip install --quiet -c $(LOCK) -e '$(1)'
endef

.PHONY: install drl robot lock serve test bench lint browser postgres clean

install: $(STAMP)

# Re-install when the project file or the lock changes or a package appears (editable installs
# map packages). The lock is a constraints file: every package at the version the suite passed with.
$(STAMP): pyproject.toml $(LOCK) $(wildcard */__init__.py)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	test -x $(UV) || $(PY) -m pip install --quiet uv==$(UV_VERSION)
	$(call locked,.[test])
	$(PY) -m agents.selfplay  # compile the training kernel once, into numba's cache
	touch $(STAMP)

# The optional deep-RL extra (JAX CPU, optax, gymnasium, highway-env): `corridor reproduce
# highway` and tests/agents/deep; with Dask's distributed for its --dask runs. Not needed to
# serve a study.
drl: $(DRL)

$(DRL): $(STAMP)
	$(call locked,.[test$(comma)drl])
	touch $(DRL)

# The in-person robot sessions' ROS bridge and bag reader (roslibpy, rosbags; docs/robot.md):
# `corridor robot bridge` / `bag` and their tests. Not needed to serve a study.
robot: $(ROBOT)

$(ROBOT): $(DRL)
	$(call locked,.[test$(comma)drl$(comma)robot])
	touch $(ROBOT)

# After an upgrade (docs/deployment.md, "Upgrading the dependencies") and a green `make test`:
# write the versions now in .venv to the lock.
lock:
	$(PY) tools/lock.py --out $(LOCK)

# Migrates ./corridor.sqlite, makes a study of the default protocol (shipped opponents) if there
# is none, prints the experimenter and participant links, and serves on HOST:PORT
# (`make serve HOST=0.0.0.0 PORT=8080`; default 127.0.0.1:8000).
HOST ?= 127.0.0.1
PORT ?= 8000
serve: install
	$(VENV)/bin/corridor serve --host $(HOST) --port $(PORT)

# Debian's Chromium drives the browser tests (Playwright cannot download its own here), and
# axe-core (npm, package-lock.json) checks their pages for WCAG 2.1 AA.
AXE := node_modules/axe-core/axe.min.js

browser: $(AXE)
	@command -v chromium >/dev/null 2>&1 || \
		{ apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; }

$(AXE): package.json package-lock.json
	npm ci --no-audit --no-fund --loglevel=error
	touch $(AXE)

# Debian's PostgreSQL: the tests start a throwaway server of it (tests/postgres.py).
postgres:
	@ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || command -v initdb >/dev/null 2>&1 || \
		{ apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql; }

# One pytest process per core (at most 4), each test file whole in one of them: a file's module
# fixtures are built once, and most tests wait on real clocks, servers and browsers. The files
# go out in the order tests/conftest.py gives them: those with slow tests first. Bytecode is
# cached even where PYTHONDONTWRITEBYTECODE is set: the suite starts a few hundred Python
# processes (servers, commands), each of which would compile the project's modules again.
test: drl robot browser postgres
	env -u PYTHONDONTWRITEBYTECODE $(PY) -m pytest -n auto --maxprocesses 4 --dist loadfile --no-loadscope-reorder --durations=30

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

bench: install
	$(PY) benchmarks/run_all.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache node_modules
