# Two entry points: `make demo` and `make test`. Both create .venv with the project if missing.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test browser bench lint clean

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[ros,viz,sweep,fit,tracking,test]"
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/jelly-twin-demo --out demo_output

test: $(STAMP) browser
	$(PY) -m pytest -n 2 --dist loadfile -q

# Chromium for the web viewer's browser test; without it (and no way to install it) that test
# skips and says why.
browser:
	-.ci/install-chromium >/dev/null

bench: $(STAMP)
	$(PY) benchmarks/run_benchmarks.py --out benchmarks/results.json

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks

clean:
	rm -rf demo_output .pytest_cache
