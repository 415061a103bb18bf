# Two entry points: `make demo` and `make test`. Both create .venv with the project if missing.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test bench lint clean

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[ros,viz,sweep,fit,tracking,test]"
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/jelly-twin-demo --out demo_output

test: $(STAMP)
	$(PY) -m pytest -n 2 --dist loadfile -q

bench: $(STAMP)
	$(PY) benchmarks/run_benchmarks.py --out benchmarks/results.json

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks

clean:
	rm -rf demo_output .pytest_cache
