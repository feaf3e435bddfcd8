# quadmodel: environment, tests and the executable report (GNU make).
#
#   make venv      .venv with the project installed editable (+ notebooks, dev extras)
#   make sysdeps   Debian packages the report needs (TeX, pandoc, fonts, MathJax)
#   make report    execute every notebook, build/html/ + build/quadmodel-report.pdf
#   make test      the whole test suite, on every core (installs what make report does)
#   make test-fast the tests not marked slow: a developer's loop, under 90 s
#   make data      regenerate the synthetic flight logs in data/synthetic/ (seeded)
#   make bench     run benchmarks/bench_*.py, one summary line each (logs in build/bench/)
#   make calibrate refit the plant additions on Table 14.1 and the twin -> data/calibrated/
#   make landing-results  notebook 16.6's landing Monte Carlo -> data/landing/ (seeded)
#   make lab       JupyterLab on notebooks/ with the project's kernel (+ kernel, nbstripout)
#   make kernel    register the 'Python (quadmodel)' kernel for any Jupyter or VS Code
#   make nbstripout  strip notebook outputs when git stages them (filter of this clone)

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.stamp
# extra arguments, e.g.  make report REPORT_ARGS=--no-pdf   make test PYTEST_ARGS='-k report'
#   make lab LAB_ARGS='--no-browser --port 8889'
REPORT_ARGS ?=
PYTEST_ARGS ?=
LAB_ARGS ?=
# JupyterLab refuses to run as root without --allow-root (containers, CI machines); kept
# outside LAB_ARGS so that giving LAB_ARGS does not drop it.
LAB_ROOT := $(if $(filter 0,$(shell id -u)),--allow-root)

# The notebooks' kernelspec names this kernel (metadata.kernelspec). Registered twice: in the
# venv (the venv's JupyterLab prefers it, so it always runs this clone) and for the user
# (~/.local/share/jupyter: a system Jupyter or VS Code finds it; the last clone registered
# wins). BLAS/OpenMP get one thread there too, as under make (see below).
KERNEL_ARGS := --name quadmodel --display-name "Python (quadmodel)" \
               --env OPENBLAS_NUM_THREADS 1 --env OMP_NUM_THREADS 1
# git's clean filter for notebooks (.gitattributes): outputs and execution counts stripped,
# cell ids kept, and of the language_info a running kernel fills in only the name stays (the
# Python version differs by machine); the committed notebooks are unchanged by it.
LANGUAGE_INFO := codemirror_mode file_extension mimetype nbconvert_exporter pygments_lexer version
NBSTRIPOUT := "$(abspath $(PY))" -m nbstripout --keep-id \
              --extra-keys "$(addprefix metadata.language_info.,$(LANGUAGE_INFO))"

# Our matrices are small (15-21 states): a multi-threaded BLAS only adds contention, and
# one thread keeps reductions in one order (same numbers on every run).
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1

# Debian packages of the report (LaTeX route; see quadmodel/report_pdf.py):
#   xelatex + fonts, pandoc (markdown -> LaTeX), DejaVu (Greek, italics, DejaVu Math),
#   MathJax 2 for the offline HTML pages.
#   poppler-utils (pdftotext, pdfinfo, pdftoppm): the PDF tests read the built PDF.
APT_PACKAGES := texlive-xetex texlive-fonts-recommended texlive-plain-generic pandoc \
                fonts-dejavu-core fonts-dejavu-extra libjs-mathjax poppler-utils
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.DEFAULT_GOAL := help
.PHONY: help venv sysdeps report test test-fast lab kernel nbstripout clean data landing-results

help:
	@echo "quadmodel make targets:"
	@echo "  make venv      create $(VENV) (with $(PYTHON)) and install the project: pip install -e '.[notebooks,dev,fast]'"
	@echo "  make sysdeps   install the missing Debian packages for the report:"
	@echo "                 $(APT_PACKAGES)"
	@echo "  make report    venv + sysdeps, then execute all notebooks and write build/html/index.html"
	@echo "                 and build/quadmodel-report.pdf   (REPORT_ARGS=--no-pdf for HTML only;"
	@echo "                 REPORT_ARGS=--with-code prints the code cells in the PDF, left out by default)"
	@echo "  make test      venv + sysdeps, then the whole test suite on every core (PYTEST_ARGS=...,"
	@echo "                 TEST_WORKERS=1 for one process)"
	@echo "  make test-fast venv, then the tests not marked slow (under 90 s; no notebooks, no TeX)"
	@echo "  make bench     venv, then run benchmarks/bench_*.py: one summary line each (logs in build/bench/)"
	@echo "  make lab       venv + kernel + nbstripout, then start JupyterLab on notebooks/"
	@echo "                 (LAB_ARGS='--no-browser --port 8889' ...; --allow-root is added when root)"
	@echo "  make kernel    register the 'Python (quadmodel)' kernel (name quadmodel) in $(VENV) and for"
	@echo "                 the user, so a system Jupyter or VS Code finds the notebooks' kernel"
	@echo "  make nbstripout  git strips notebook outputs when staging them (filter in this clone's"
	@echo "                 .git/config), so a notebook saved with outputs still commits clean"
	@echo "  make data      regenerate data/synthetic/*.csv (Appendix A.1, A.3, A.5 flights; seed 0)"
	@echo "  make calibrate refit disturbances and delay on Table 14.1 -> data/calibrated/table_14_1_fit.toml"
	@echo "  make landing-results  fly notebook 16.6's landing Monte Carlo (seed 0, ~20 min on 2 cores)"
	@echo "                 -> data/landing/campaigns.csv, turbulence.csv, ensemble.csv.gz, variants.csv,"
	@echo "                 the code version in their header"
	@echo "  make clean     remove build/ and the generated figures (keeps $(VENV))"

venv: $(STAMP)

# Re-installs only when pyproject.toml is newer than the stamp.
$(STAMP): pyproject.toml
	@if [ ! -x $(PY) ]; then \
	  echo "Creating $(VENV) with $(PYTHON)"; \
	  $(PYTHON) -m venv $(VENV) || { rm -rf $(VENV); \
	    echo "error: '$(PYTHON) -m venv' failed; on Debian/Ubuntu: apt-get install python3-venv" >&2; \
	    exit 1; }; \
	fi
	$(PY) -m pip install --disable-pip-version-check -e '.[notebooks,dev,fast]'
	@touch $@

sysdeps:
	@if ! command -v dpkg-query >/dev/null 2>&1; then \
	  echo "sysdeps: not a Debian system; install the equivalents of: $(APT_PACKAGES)"; \
	  exit 0; \
	fi; \
	missing=""; \
	for p in $(APT_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" \
	    || missing="$$missing $$p"; \
	done; \
	if [ -z "$$missing" ]; then \
	  echo "sysdeps: all report packages are installed"; \
	else \
	  echo "sysdeps: installing$$missing"; \
	  $(SUDO) apt-get update -q \
	  && $(SUDO) env DEBIAN_FRONTEND=noninteractive \
	     apt-get install -y -q --no-install-recommends $$missing; \
	fi

report: venv sysdeps
	$(PY) -m quadmodel report --notebooks notebooks --out build $(REPORT_ARGS)

# The synthetic logs are committed; this regenerates them from the seed (deterministic).
data: venv
	$(PY) -m quadmodel.identification.synthetic data/synthetic

# Computed output, committed: the plant additions fitted to Table 14.1, then the flight twin's
# grid, folds and ensemble on them (deterministic; the twin ~15 min on 2 cores).
CAL_WORKERS ?= $(shell nproc 2>/dev/null || echo 2)
.PHONY: calibrate
calibrate: venv
	@start=$$(date +%s); \
	$(PY) -m quadmodel calibrate data/calibrated/table_14_1_fit.toml && \
	$(PY) -m quadmodel validate --recompute --workers $(CAL_WORKERS) && \
	echo "make calibrate: $$(( $$(date +%s) - start )) s"

# Computed output, committed: notebook 16.6's landing Monte Carlo of seed 0: 8 x 1000 runs,
# 8 x 300 near-ground turbulence runs, 53 ensemble plants x 1000 and 8 variants x 200
# (deterministic, ~20 min on 2 cores); tests/test_landing_results.py re-flies slices.
landing-results: venv
	$(PY) -c 'import multiprocessing as mp, concurrent.futures as cf; \
	from quadmodel.studies import landing_results as LR; \
	pool = cf.ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")); \
	version = "$(shell git rev-parse --short HEAD)"; \
	LR.write_campaigns("data/landing/campaigns.csv", 1000, 0, version=version, executor=pool); \
	LR.write_campaigns("data/landing/turbulence.csv", 300, 0, version=version, executor=pool, \
	                   campaigns=LR.TURBULENCE_CAMPAIGNS, name="TURBULENCE_CAMPAIGNS"); \
	LR.write_campaigns("data/landing/ensemble.csv.gz", 1000, 0, version=version, executor=pool, \
	                   campaigns=LR.ensemble_campaigns(), name="ensemble_campaigns()"); \
	LR.write_campaigns("data/landing/variants.csv", 200, 0, version=version, executor=pool, \
	                   campaigns=LR.VARIANT_CAMPAIGNS, name="VARIANT_CAMPAIGNS")'

# pytest-xdist: one worker per core; TEST_WORKERS=1 runs in one process (-n 0). worksteal:
# a worker that runs out takes tests queued for the other, so neither idles at the end.
TEST_WORKERS ?= auto
XDIST = $(if $(filter 1,$(TEST_WORKERS)),-n 0,-n $(TEST_WORKERS) --dist worksteal)

# The PDF and HTML tests need the report's Debian packages: `make test` installs them as
# `make report` does, so it passes alone on a fresh machine, before or after `make report`.
test: venv sysdeps
	$(PY) -m pytest $(XDIST) $(PYTEST_ARGS)

test-fast: venv
	$(PY) -m pytest -m "not slow" $(XDIST) $(PYTEST_ARGS)

# Each benchmarks/bench_*.py prints its summary line last; that line is shown, the rest of
# its output (stdout, stderr) stays in build/bench/. Timings are printed, never asserted.
.PHONY: bench
bench: venv
	@mkdir -p build/bench; status=0; \
	for f in benchmarks/bench_*.py; do \
	  name=$$(basename $$f .py); \
	  if $(PY) $$f > build/bench/$$name.out 2> build/bench/$$name.err; then \
	    echo "$$name: $$(tail -n 1 build/bench/$$name.out)"; \
	  else \
	    echo "$$name: FAILED (see build/bench/$$name.err)"; status=1; \
	  fi; \
	done; exit $$status

lab: kernel nbstripout
	$(VENV)/bin/jupyter lab notebooks/ $(LAB_ROOT) $(LAB_ARGS)

kernel: venv
	$(PY) -m ipykernel install --sys-prefix $(KERNEL_ARGS)
	$(PY) -m ipykernel install --user $(KERNEL_ARGS)

# Not part of `make venv`: CI and `make test` need no git configuration; whoever edits
# notebooks (make lab) gets it. required: a failing filter stops `git add` instead of
# committing outputs. No diff textconv: `git diff --cached` and `git log -p` show the blobs
# as committed, so outputs that got in some other way are seen.
nbstripout: venv
	@if git rev-parse --is-inside-work-tree >/dev/null 2>&1; then \
	  git config filter.nbstripout.clean '$(NBSTRIPOUT)' \
	  && git config filter.nbstripout.smudge cat \
	  && git config filter.nbstripout.required true \
	  && echo "nbstripout: git strips notebook outputs when staging them (.gitattributes)"; \
	else \
	  echo "nbstripout: not a git work tree; nothing to set up"; \
	fi

# Generated figures are the files .gitignore ignores in figures/ (tracked files stay).
clean:
	rm -rf build
	@if git rev-parse --is-inside-work-tree >/dev/null 2>&1; then \
	  git clean -f -q -X -- figures/; \
	else \
	  rm -f figures/*.png figures/*.pdf figures/*.svg; \
	fi
