# busuq: two commands do all the set-up on a fresh machine.
#   make demo   - create .venv (first use), run the paper's UQ study, write out/paper/
#   make test   - create .venv (first use), run the test suite
#   make check-wheel - build the wheel, install it (not editable) into a fresh venv, run the CLI
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.busuq-installed
# make test: pytest-xdist workers, one per core, handing tests to each other as they go
# (worksteal: a module's fixtures may be built on both workers, which costs less than the
# tail of the longest files); one BLAS thread per worker (two workers with BLAS threads
# beside them on two cores were 10 % slower)
TEST_WORKERS ?= 2
TEST_DIST    ?= worksteal

.PHONY: demo test check-wheel lint bench clean-venv

$(STAMP): pyproject.toml constraints.txt requirements-dev.txt setup.py envs/_airspring.c envs/_episode.c
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip setuptools wheel
	$(PY) -m pip install -q -c constraints.txt -r requirements-dev.txt
	$(PY) -m pip install -q -c constraints.txt --no-build-isolation --no-deps -e .
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/busuq uq paper --out out/paper
	@echo "open out/paper/report.md"

test: $(STAMP)
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 \
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist $(TEST_DIST) --durations=15

check-wheel:
	PYTHON=$(PYTHON) .ci/check_wheel.sh

lint: $(STAMP)
	$(VENV)/bin/ruff check .

bench: $(STAMP)
	$(PY) benchmarks/bench_model.py

clean-venv:
	rm -rf $(VENV)
