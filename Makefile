# pickbus: every target does its own set-up, so `make demo` and `make test` work on a fresh Debian machine.
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
APT_PKGS := libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 ffmpeg
# what only the system tests need: docker-compose 1.29 validates compose.yaml (tests/system/test_compose.py);
# chromium renders the tournament report headless (tests/system/test_tournament.py)
TEST_APT_PKGS := docker-compose chromium
STAMP_APT := $(VENV)/.apt-done
STAMP_APT_TEST := $(VENV)/.apt-test-done
STAMP_PIP := $(VENV)/.pip-done
STAMP_ASSETS := $(VENV)/.assets-done
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: setup demo test check bench proto proto-check typecheck lock clean franky-sim toxiproxy docs

# franky-sim (the libfranka protocol peer the gateway tests talk to) pulls in pinocchio (~700 MB):
# it gets its own venv in the project's cache, never .venv (tests/system/test_gateway.py finds it there)
PICKBUS_CACHE ?= $(HOME)/.cache/pickbus
FRANKY_SIM_VERSION := 1.0.4
FRANKY_SIM_VENV := $(PICKBUS_CACHE)/franky-sim-venv
STAMP_FRANKY := $(FRANKY_SIM_VENV)/.franky-sim-$(FRANKY_SIM_VERSION)-done
# Toxiproxy (the fault-injection TCP proxy between the two hosts' routers in tests/system/test_link.py
# and `pickbus bench link`), built from source with Go, pinned; pickbus.testing.toxiproxy finds it there
GO ?= $(shell command -v go 2>/dev/null || echo /usr/local/go/bin/go)
TOXIPROXY_VERSION := v2.11.0
TOXIPROXY_DIR := $(PICKBUS_CACHE)/toxiproxy-$(TOXIPROXY_VERSION)
STAMP_TOXIPROXY := $(TOXIPROXY_DIR)/.toxiproxy-done
export PICKBUS_CACHE

setup: $(STAMP_ASSETS)

# $(call apt_install,PKGS): install the missing Debian packages (as root), or say which are missing
apt_install = if ! dpkg -s $(1) >/dev/null 2>&1; then \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(1); \
	  else echo "missing apt packages: sudo apt-get install $(1)"; exit 1; fi; fi

$(STAMP_APT):
	@mkdir -p $(VENV)
	@$(call apt_install,$(APT_PKGS))
	@touch $@

$(STAMP_APT_TEST): $(STAMP_APT)
	@$(call apt_install,$(TEST_APT_PKGS))
	@touch $@

# the pinned set is installed with uv (pinned too, from PyPI): the same versions as pip installs from
# constraints.txt, in a fraction of pip's time (`make setup` in a fresh clone, warm caches: 34 s with pip).
# --compile-bytecode as pip does: where PYTHONDONTWRITEBYTECODE is set (CI's machines) a package
# installed without its .pyc is compiled again by every process that imports it (the lockstep pass
# 390 -> 463 s)
$(STAMP_PIP): $(STAMP_APT) pyproject.toml setup.py constraints.txt
	@[ -x $(BIN)/python ] || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --disable-pip-version-check -c constraints.txt uv
	$(BIN)/uv pip install -q --python $(BIN)/python -c constraints.txt setuptools wheel
	$(BIN)/uv pip install -q --compile-bytecode --python $(BIN)/python -c constraints.txt -e '.[dev,real,course,docs]'
	@touch $@

$(STAMP_ASSETS): $(STAMP_PIP)
	$(BIN)/pickbus setup
	@touch $@

demo: setup
	$(BIN)/pickbus demo --out runs

$(STAMP_FRANKY):
	@[ -x $(FRANKY_SIM_VENV)/bin/python ] || $(PY) -m venv $(FRANKY_SIM_VENV)
	$(FRANKY_SIM_VENV)/bin/pip install -q --upgrade pip
	$(FRANKY_SIM_VENV)/bin/pip install -q franky-sim==$(FRANKY_SIM_VERSION)
	@touch $@

franky-sim: $(STAMP_FRANKY)

# the module's cmd/server builds a binary named `server`: renamed toxiproxy-server (what upstream ships)
$(STAMP_TOXIPROXY):
	@[ -x "$(GO)" ] || { echo "Go is missing (needed to build Toxiproxy $(TOXIPROXY_VERSION)): install it from https://go.dev/dl/, e.g. curl -sSL https://go.dev/dl/go1.23.4.linux-amd64.tar.gz | sudo tar -C /usr/local -xz; then export PATH=$$PATH:/usr/local/go/bin"; exit 1; }
	@mkdir -p $(TOXIPROXY_DIR)
	cd $(TOXIPROXY_DIR) && GOBIN=$(TOXIPROXY_DIR) GOFLAGS=-buildvcs=false $(GO) install -ldflags "-X github.com/Shopify/toxiproxy/v2.Version=$(TOXIPROXY_VERSION)" github.com/Shopify/toxiproxy/v2/cmd/server@$(TOXIPROXY_VERSION)
	mv -f $(TOXIPROXY_DIR)/server $(TOXIPROXY_DIR)/toxiproxy-server
	@touch $@

toxiproxy: $(STAMP_TOXIPROXY)

# every tier: tests/unit, tests/bus and tests/system, in two passes. First every test but the realtime
# ones, TEST_WORKERS at a time (pytest-xdist; a file is one unit of work, the longest handed out first:
# tests/conftest.py): lockstep matches are a function of their seed whatever runs beside them. (Three
# workers on two cores filled more of the time a worker waits, CPU idle 22 % -> 10 %, but showed three
# tests of this pass that still depend on load; two were fixed, and CI then found a third: two until
# the pass is clean at three, see docs/results.md.) Then the realtime ones (`-m realtime`: against a wall-clock peer, or asserting wall-clock
# latencies) one at a time, with no other test beside them and mypy beside them: beside the first pass,
# even at nice 19, their wall-clock peers ran late (the pass 289 -> 460 s, lockstep-pass tests with a
# sim at --speed 1 failed), and two at a time they stretched each other (175 s, plus 117 s for the
# franky-sim tests that could not share the machine: no faster than 289 s one at a time). Every pass
# runs; the target fails if one failed. First the sources are compiled to bytecode: the suite starts
# some 500 Python processes, and where PYTHONDONTWRITEBYTECODE is set (CI's machines) each would
# compile every pickbus module it imports again (0.05-0.15 s of CPU a process; Python still reads .pyc).
TEST_WORKERS ?= 2
XDIST := --dist loadgroup --no-loadscope-reorder
test: setup $(STAMP_APT_TEST) $(STAMP_FRANKY) $(STAMP_TOXIPROXY)
	$(BIN)/python -m compileall -q -j 0 pickbus services bridge > /dev/null
	rc=0; \
	$(BIN)/python -m pytest -q --durations=20 -n $(TEST_WORKERS) $(XDIST) -m "not realtime" tests || rc=$$?; \
	$(BIN)/mypy > $(VENV)/mypy.log 2>&1 & mypy=$$!; \
	$(BIN)/python -m pytest -q --durations=10 -m realtime tests || rc=$$?; \
	wait $$mypy || rc=$$?; \
	echo "== mypy"; cat $(VENV)/mypy.log; \
	exit $$rc

# the fast tier alone (under a minute): tests/unit starts no process, router or sim process, so it needs
# neither the test-only apt packages nor franky-sim; mypy is `make typecheck`
check: setup
	$(BIN)/python -m pytest -q --durations=20 tests/unit

bench: setup
	$(BIN)/pickbus bench bus --json

proto: $(STAMP_PIP)
	$(BIN)/python -m pickbus.protogen

proto-check: $(STAMP_PIP)
	$(BIN)/python -m pickbus.protogen --check

typecheck: $(STAMP_PIP)
	$(BIN)/mypy

# the docs site into site/: the generated pages first (pickbus docs: the CLI reference, the key table),
# then a strict build (a broken link, anchor or a page outside the nav fails it); tests/test_docs.py
# checks the same in `make test`
docs: $(STAMP_PIP)
	$(BIN)/pickbus docs
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict -d site

lock: $(STAMP_PIP)
	$(BIN)/pip freeze --exclude-editable | sed '/^pickbus/d' > constraints.txt.new && mv constraints.txt.new constraints.txt

clean:
	rm -rf $(VENV) runs .pytest_cache site
