# acc-bench: the two commands are `make demo` and `make test`; each does its own set-up.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
RUN    ?= runs/demo.h5

.PHONY: setup demo test test-fast sysdeps bench paper-figures clean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,audio,ni]'
	@touch $(STAMP)

setup: $(STAMP)

# identify -> synthesize -> evaluate --report on the simulated bench
demo: $(STAMP)
	@mkdir -p runs
	$(BIN)/acc-bench identify protocols/paper_bench.toml -o $(RUN) --force
	$(BIN)/acc-bench synthesize $(RUN) --force
	$(BIN)/acc-bench evaluate $(RUN) --report --force
	@echo
	@echo "Report: $(abspath $(basename $(RUN))_report/report.html)"

# system packages the hardware-emulation tests need (jackd2, libportaudio2, chromium): installed
# where missing when we are root, reported otherwise
sysdeps:
	@sh scripts/sysdeps.sh

# one BLAS thread per process: the suite's small matrices gain nothing from threads, and on a
# loaded 2-core machine OpenBLAS's threading makes expm several times slower
export OPENBLAS_NUM_THREADS ?= 1

test: $(STAMP) sysdeps
	$(BIN)/python -m pytest -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

paper-figures: $(STAMP)
	$(BIN)/acc-bench paper-figures --out figures

clean:
	rm -rf runs figures/*.png figures/*.pdf .pytest_cache
