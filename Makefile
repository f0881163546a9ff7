# vsibf: the compendium's commands.  See README.md.
#   make reproduce   regenerate every figure and table (creates .venv if missing); options
#                    go through ARGS, e.g.
#                    make reproduce ARGS='--only 09_hardware_calibration -p port=/dev/ttyUSB0'
#                    make reproduce ARGS=--quick      (small run into build/quick/)
#   make report      static HTML report of the last run in build/report/, or of the
#                    committed figures/ and paper_tables/ when nothing ran here (ARGS as
#                    for python -m vsibf report, e.g. ARGS='--build build/quick')
#   make test        ruff (lint, format), unit tests + notebooks with quick parameters
#   make lab         JupyterLab on notebooks/ (for teaching)
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
CONSTRAINTS := requirements/constraints.txt
STAMP  := $(VENV)/.vsibf-installed
LABSTAMP := $(VENV)/.vsibf-lab-installed
REPORTSTAMP := $(VENV)/.vsibf-report-installed

.PHONY: reproduce report verify test lab venv benchmark clean

$(PY):
	$(PYTHON) -m venv $(VENV)

# uv (pinned in the constraints) installs the pins: the same versions as pip (`pip freeze`
# of both venvs compared), 13 s against pip's 93 s on a 2-core host (`time`, same mirror).
# --compile-bytecode: write the .pyc files at install, as pip does; uv does not by default,
# and where PYTHONDONTWRITEBYTECODE is set (many container images) every process would
# then compile every module it imports (a notebook kernel's imports: 13 s instead of 6 s).
UV := $(VENV)/bin/uv
INSTALL := $(UV) pip install --quiet --compile-bytecode --python $(PY) -c $(CONSTRAINTS)

$(UV): $(PY) $(CONSTRAINTS)
	$(PY) -m pip install --quiet --disable-pip-version-check -c $(CONSTRAINTS) uv
	@touch $(UV)

$(STAMP): $(UV) pyproject.toml
	$(INSTALL) -e ".[test]"
	@touch $(STAMP)

venv: $(STAMP)

reproduce: $(STAMP)
	$(PY) -m vsibf reproduce $(ARGS)

# Compare the last run's tables (or ARGS='--build DIR') with the committed ones.
verify: $(STAMP)
	$(PY) -m vsibf verify $(ARGS)

# The report needs only the package and its report extra (no test or lab tools); pip's and
# the build backend's chatter goes to a log, shown only if the install fails.  Works on a
# fresh clone at once: with no run, the report shows the committed figures and tables.
REPORTLOG := $(VENV)/report-install.log
$(REPORTSTAMP): $(UV) pyproject.toml
	@echo "make report: installing vsibf[report] into $(VENV) (log: $(REPORTLOG))"
	@{ $(INSTALL) -e ".[report]"; \
	 } > $(REPORTLOG) 2>&1 || { tail -n 30 $(REPORTLOG); \
	   echo "make report: install failed, see $(REPORTLOG)"; exit 1; }
	@touch $(REPORTSTAMP)

report: $(REPORTSTAMP)
	@$(PY) -m vsibf report $(ARGS)

# Style first (seconds), then the suite: ruff lint + format check, then pytest on one
# pytest-xdist worker per core, each module whole on one worker (its module fixtures built
# once), the heavy modules first (tests/conftest.py orders them and shares the quick run of
# every notebook between the workers).
# 367 s against 657 s in one process here (2 cores, within an hour).  ARGS='-n 0': one process.
test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m pytest -n auto --dist loadscope --no-loadscope-reorder $(ARGS)

$(LABSTAMP): $(STAMP)
	$(INSTALL) -e ".[test,lab]"
	@touch $(LABSTAMP)

# Jupyter refuses to run as root unless told; containers often run as root.
ROOT_FLAG := $(if $(filter 0,$(shell id -u)),--allow-root,)

lab: $(LABSTAMP)
	$(VENV)/bin/jupyter lab --notebook-dir=notebooks $(ROOT_FLAG) $(ARGS)

benchmark: $(STAMP)
	$(PY) benchmarks/bench_etching.py
	$(PY) benchmarks/bench_line.py
	$(PY) benchmarks/bench_2d.py
	$(PY) benchmarks/bench_aperture.py
	$(PY) benchmarks/bench_dwell2d.py
	$(PY) benchmarks/bench_ensemble.py
	$(PY) benchmarks/bench_headtohead.py
	$(PY) benchmarks/bench_kernels.py
	$(PY) benchmarks/bench_member_issue19.py
	$(PY) benchmarks/bench_removal_operator.py
	$(PY) benchmarks/bench_line_paths.py
	$(PY) benchmarks/bench_pool_threads.py

clean:
	rm -rf build .pytest_cache
