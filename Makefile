# The two commands of the README: `make report` and `make test`. Both set up
# everything first: the virtual environment, the project, a libLLVM for Dr.Jit.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: report test test-all mutate setup references bench bench-oracle readme-pictures clean

report: setup
	$(BIN)/harness sweep --repeats 3 > /dev/null
	$(BIN)/harness run

test: setup
	$(BIN)/python -m pytest -m "not slow"

test-all: setup
	$(BIN)/python -m pytest

# Mutation testing of the judge ([tool.mutmut] in pyproject.toml; not in `make test` or CI: hours on two cores,
# resumable). Then the score per module; `python tools/mutation_scores.py --readme` puts it in the README.
mutate: setup
	$(BIN)/python -m pip install --quiet -e '.[test,mutate]'
	$(BIN)/mutmut run --max-children $(shell nproc)
	$(BIN)/python tools/mutation_scores.py

references: setup
	$(BIN)/harness reference

bench-oracle: setup
	$(BIN)/python benchmarks/oracle_throughput.py

# The README's pictures (docs/img/), from a real failing run in headless Chromium.
readme-pictures: setup
	@$(BIN)/python tests/browser_setup.py --ensure
	$(BIN)/python tools/readme_pictures.py

bench: setup
	$(BIN)/harness bench

setup: $(STAMP)
	@$(BIN)/python -m harness.llvm --ensure
	@$(BIN)/python tests/browser_setup.py --ensure

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

clean:
	rm -rf $(VENV) reports/2* reports/latest reports/stiff-latest reports/sweep-latest
