# driftnav — two set-up commands: `make demo` and `make test` (see README.md).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp

.PHONY: demo test install bench chromium postgresql clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[shore,test]'
	touch $(STAMP)

install: $(STAMP)

# Headless Chromium renders the offline HTML maps in the tests (Debian's package; root only).
chromium:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >/dev/null 2>&1 || \
	  echo "note: chromium not installed; the HTML map rendering test will be skipped"; }

# PostgreSQL runs the gateway's test suite a second time against a real server (Debian's
# package; root only). The tests start their own throw-away cluster with pg_ctl.
postgresql:
	@ls /usr/lib/postgresql/*/bin/pg_ctl >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql) >/dev/null 2>&1 || \
	  echo "note: postgresql not installed; the gateway's PostgreSQL tests will be skipped"; }

# The demo writes to the default workspace (./driftnav-data, or $$DRIFTNAV_HOME), where every
# other driftnav command looks, so README's next commands find its policies.
demo: $(STAMP)
	$(VENV)/bin/driftnav demo

# tasks.warm compiles the numba kernels into their caches first, side by side (47-81 s on a
# fresh checkout of the 2-core machine, 3 s when warm), instead of inside the tests' first solves.
test: $(STAMP) chromium postgresql
	$(PY) -m tasks.warm
	$(PY) -m pytest -q -p no:cacheprovider -n auto --maxprocesses 4 --dist loadgroup --durations=15

bench: $(STAMP)
	$(PY) -m pip install -q -e '.[bench]'
	$(PY) benchmarks/solve.py
	$(PY) benchmarks/ingest.py
	$(PY) benchmarks/catalog_queries.py
	$(PY) benchmarks/daily.py

clean:
	rm -rf $(VENV) .pytest_cache   # keeps ./driftnav-data (your runs); delete it by hand
