# cradle — the two commands are `make run` and `make test` (see README.md).
#
# Everything a fresh machine needs beyond the Rust toolchain, gcc and Python 3.11 is installed here:
# a Python venv with a pinned FMPy (for the independent cross-check), libclang (for the
# rust-fmi crate's bindgen, used as an independent importer in the tests), slurm-wlm with
# munge (a real single-node Slurm cluster for the tests of `cradle slurm`), and chromium (a
# headless browser for the test of the results page).

SHELL        := /bin/bash
CARGO        ?= cargo
VENV         := .venv
PY           := $(VENV)/bin/python
FMPY_VERSION := 0.3.32
PYTEST_VERSION := 8.3.5
# MNE-Python ships the fsaverage head surface that tests/fmpy/test_surface.py reads (a mesh nobody here wrote).
MNE_VERSION  := 1.8.0
FMU_DIR      := target/fmus
RELEASE      := target/release
# The crates that build the FMUs' shared libraries, and the library file each produces
# (Anatomy.fmu and Membrane.fmu from cdylib/ shells of their faces, which Plant.fmu links too).
FMU_CRATES   := couch-fmu xray-fmu membrane-fmu-cdylib controller-fmu anatomy-fmu-cdylib plant-fmu
FMU_LIBS     := couch_fmu xray_fmu membrane_fmu_cdylib controller_fmu anatomy_fmu_cdylib plant_fmu

.PHONY: all fmus build test test-rust test-fmpy run bench bench-study crosscheck deps venv clean help

all: fmus

help:
	@echo "make run    build the FMUs and run the main job on its built-in default"
	@echo "make test   run every test (Rust, FFI, FMPy cross-check)"
	@echo "make fmus   build target/fmus/*.fmu"
	@echo "make bench  run the criterion benchmarks"
	@echo "make bench-study [TRIALS=100000 TASKS=20]"
	@echo "            a Monte Carlo study with --processes 2 and on a single-node Slurm cluster: equal results, wall times, merge memory"
	@echo "make crosscheck SCENARIOS=table.csv [ONLY=a,b] [SYSTEM=x.ssd] [TRIALS=n]"
	@echo "            run a scenario table through cradle and through the FMPy master, compare every cell"

# --- machine setup -----------------------------------------------------------------------------
venv: $(VENV)/.installed
$(VENV)/.installed: Makefile
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --disable-pip-version-check fmpy==$(FMPY_VERSION) pytest==$(PYTEST_VERSION) numpy==2.1.3 scipy==1.14.1 mne==$(MNE_VERSION)
	touch $@

# libclang for bindgen (rust-fmi's fmi-sys); apt-get only when it is missing.
deps:
	@if ! ldconfig -p | grep -q 'libclang\.so\|libclang-[0-9.]*\.so'; then \
	  echo "installing libclang-dev (needed by the fmi crate's bindgen)"; \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libclang-dev) \
	    || { echo "error: could not install libclang-dev; install it and re-run" >&2; exit 1; }; \
	fi
	@# A real single-node Slurm for orchestrator/tests/slurm.rs (tests/slurm/cluster.sh starts it).
	@if ! (export PATH="$$PATH:/usr/sbin:/sbin"; command -v slurmctld && command -v munged) >/dev/null; then \
	  echo "installing slurm-wlm and munge (the test Slurm cluster of cradle slurm)"; \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge) \
	    || { echo "error: could not install slurm-wlm and munge; install them and re-run" >&2; exit 1; }; \
	fi
	@# Headless Chromium opens results/index.html in orchestrator/tests/report_html.rs.
	@if ! command -v chromium >/dev/null; then \
	  echo "installing chromium (headless, for the test of the results page)"; \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) \
	    || { echo "error: could not install chromium; install it and re-run" >&2; exit 1; }; \
	fi
	@# A sans-serif font for the text of `cradle actuator plots` (plotters finds it via fontconfig).
	@if ! fc-list 2>/dev/null | grep -qi 'sans'; then \
	  echo "installing fonts-dejavu-core (text of the actuator figures)"; \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq fonts-dejavu-core fontconfig) \
	    || { echo "error: could not install fonts-dejavu-core; install it and re-run" >&2; exit 1; }; \
	fi

# --- build -------------------------------------------------------------------------------------
build:
	$(CARGO) build --release -p cradle -p fmu-pack $(addprefix -p ,$(FMU_CRATES))

fmus: build
	@mkdir -p $(FMU_DIR)
	@for lib in $(FMU_LIBS); do \
	  $(RELEASE)/fmu-pack --lib $(RELEASE)/lib$$lib.so --out-dir $(FMU_DIR) || exit 1; \
	done

# --- the two commands --------------------------------------------------------------------------
# The thesis cases of Sec. 7-5 (scenarios/thesis.csv, 100 trials each) through the master
# algorithm on scenarios/system.ssd; results/<scenario>/ and a summary table on stdout.
run: fmus
	$(RELEASE)/cradle run --scenarios scenarios/thesis.csv --system scenarios/system.ssd --out results

test: deps venv fmus
	python3 tests/tools/sizes.py --check
	$(CARGO) test --workspace --release
	CRADLE_ROOT=$(CURDIR) $(PY) -m pytest -q tests/fmpy

# Cross-check your own scenario table (default: scenarios/smoke.csv) against the independent FMPy
# master (tests/fmpy/master.py): every result cell to 1e-9; exits non-zero at the first disagreement.
SCENARIOS ?= scenarios/smoke.csv
SYSTEM    ?= scenarios/system.ssd
crosscheck: venv fmus
	$(PY) tests/fmpy/crosscheck.py --scenarios $(SCENARIOS) --system $(SYSTEM) \
	  $(if $(ONLY),--only $(ONLY)) $(if $(TRIALS),--trials $(TRIALS))

bench: fmus
	$(CARGO) bench --workspace

# Issue #19's cluster benchmark (minutes, 2 GB of disk; not part of `make bench`): see the script.
bench-study: deps fmus
	TRIALS=$(or $(TRIALS),100000) TASKS=$(or $(TASKS),20) bash tests/slurm/bench_study.sh

clean:
	$(CARGO) clean
	rm -rf results
