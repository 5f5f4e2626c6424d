# tdcr-mdn: `make run` runs the whole pipeline, `make test` the test suite and lint.
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# the cluster launchers (submitit, Ray) the slow tests exercise: pip install -e '.[cluster]'
CLUSTER_STAMP := $(VENV)/.installed-cluster
export MLFLOW_DISABLE_TELEMETRY := true
export DVC_NO_ANALYTICS := 1
export PYTHONHASHSEED := 0
export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)

.PHONY: run test test-slow lint format bench demo clean-outputs sysdeps risk-full plan-study \
  plots readme-numbers dashboard-check chromium paper paper-numbers rao rao-numbers

$(STAMP): pyproject.toml
	@$(MAKE) --no-print-directory sysdeps
	@test -x $(PY) || { command -v $(PYTHON) >/dev/null || { echo "error: $(PYTHON) not found; install Python 3.11 or run 'make PYTHON=/path/to/python3.11 ...'"; exit 1; }; $(PYTHON) -m venv $(VENV); }
	$(PY) -m pip install --quiet --upgrade pip
	# torch first and pinned: anything else would pull a multi-GB CUDA build.
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev]'
	# compile the rod solver's, the sampling and the risk kernels once into numba's cache (about 30 s)
	$(PY) -c 'from tdcr_mdn.robot import kernels; from tdcr_mdn.models import actuation_kernels as a; from tdcr_mdn.planning import risk_kernels as r; kernels.warm_up(); a.warm_up(); r.warm_up()'
	@touch $(STAMP)

$(CLUSTER_STAMP): $(STAMP) pyproject.toml
	$(PY) -m pip install --quiet -e '.[dev,cluster]'
	@touch $(CLUSTER_STAMP)

# open3d needs libusb-1.0 at import time.
sysdeps:
	@if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing libusb-1.0-0 (needed by open3d)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null; \
	  else \
	    echo "error: open3d needs the system library libusb-1.0 (Debian/Ubuntu: sudo apt-get install libusb-1.0-0; Fedora: sudo dnf install libusb1; macOS: brew install libusb)"; exit 1; \
	  fi; \
	fi

# The MLflow dashboard check uses the system's headless Chromium (Debian package chromium).
chromium:
	@if ! command -v chromium >/dev/null && ! command -v chromium-browser >/dev/null \
	  && ! command -v google-chrome >/dev/null; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing chromium (headless browser of make dashboard-check)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	  else \
	    echo "error: make dashboard-check needs Chromium (Debian/Ubuntu: sudo apt-get install chromium; Fedora: sudo dnf install chromium; macOS: brew install --cask chromium)"; exit 1; \
	  fi; \
	fi

# `mlflow server` on 127.0.0.1 over a nano sweep's store (or DASHBOARD_STORE, e.g.
# sqlite:///$(CURDIR)/mlflow.db after make run): the sweep's runs, a child's metric charts and
# the registry in headless Chromium must show the parent, its children and the registered
# model; screenshots and pages go to reports/dashboard/.
DASHBOARD_STORE ?=
DASHBOARD_SWEEP ?= n_components
DASHBOARD_MODEL ?= $(if $(DASHBOARD_STORE),tdcr-mdn,tdcr-mdn-nano)
dashboard-check: $(STAMP) chromium
	TDCR_DASHBOARD_DIR=$(CURDIR)/reports/dashboard TDCR_DASHBOARD_STORE=$(DASHBOARD_STORE) \
	  TDCR_DASHBOARD_SWEEP=$(DASHBOARD_SWEEP) TDCR_DASHBOARD_MODEL=$(DASHBOARD_MODEL) \
	  $(PY) -m pytest -m slow -p no:cacheprovider tests/tracking/test_dashboard.py

# the root pipeline only (dvc.yaml; the paper study, studies/paper/dvc.yaml, is `make paper`),
# then the wall time of every stage, as the run that wrote each stage's outputs measured it
run: $(STAMP)
	$(VENV)/bin/dvc repro dvc.yaml
	@$(PY) -m tdcr_mdn.readme_numbers --stage-times reports

# The paper-scale study (README): data=paper through simulate, the K sweep, evaluation, the
# Cosserat timing and the collapse ablation (studies/paper/dvc.yaml; MLflow experiments
# tdcr-mdn-paper/*), then its README block. 25 to 60 min on 2 cores; a re-run resumes.
paper: $(STAMP)
	$(VENV)/bin/dvc repro studies/paper/dvc.yaml
	@$(MAKE) --no-print-directory paper-numbers

# the README's paper-study block from the study's outputs (after make paper)
paper-numbers: $(STAMP)
	$(PY) -m tdcr_mdn.paper_numbers README.md reports models

# The second robot (README, "A second robot"): Rao et al.'s two-segment, six-tendon robot
# through simulate, the K = 1..10 sweep, evaluation and the Cosserat benchmark on the
# default preset (studies/rao_2seg/dvc.yaml; MLflow experiments tdcr-mdn-rao_2seg/*), then
# its README block, which sets the reference robot's sweep and evaluation beside (the root
# pipeline's stages up to evaluate: up to date after make run, else about 4 min). About
# 6 min on 2 cores; a re-run resumes.
rao: $(STAMP)
	$(VENV)/bin/dvc repro dvc.yaml:evaluate
	$(VENV)/bin/dvc repro studies/rao_2seg/dvc.yaml
	@$(MAKE) --no-print-directory rao-numbers

# the README's two-robot block from both robots' outputs (after make run and make rao)
rao-numbers: $(STAMP)
	$(PY) -m tdcr_mdn.robot_numbers README.md reports

# `dvc plots show` offline: DVC's page with the Vega libraries inlined (no CDN) ->
# reports/dvc_plots/index.html (tdcr_mdn.dvc_plots)
plots: $(STAMP)
	$(PY) -m tdcr_mdn.dvc_plots .cache/dvc/offline_page.html
	$(VENV)/bin/dvc plots show --html-template .cache/dvc/offline_page.html -o reports/dvc_plots

# the README's "What `make run` gives" block from reports/metrics/*.json (after make run)
readme-numbers: $(STAMP)
	$(PY) -m tdcr_mdn.readme_numbers README.md reports

demo: $(STAMP)
	$(VENV)/bin/tdcr-demo

test: $(STAMP)
	$(PY) -m pytest
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# the slow tests include the launchers (the cluster extra) and the dashboard check (Chromium:
# installed where it can be; where it cannot, that one test skips and says why)
test-slow: $(CLUSTER_STAMP)
	@$(MAKE) --no-print-directory chromium || echo "warning: no Chromium, tests/tracking/test_dashboard.py will skip"
	$(PY) -m pytest -m slow

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: $(STAMP)
	$(VENV)/bin/ruff check --fix .
	$(VENV)/bin/ruff format .

# the project's own runs go to the pipeline's MLflow experiments (tdcr-mdn/<kind>); a
# command run by hand goes to tdcr-mdn-adhoc/<kind> (README, "MLflow experiments")
PIPELINE_TRACKING = tracking.project=tdcr-mdn

bench: $(STAMP)
	$(VENV)/bin/tdcr-bench robot $(PIPELINE_TRACKING)
	$(VENV)/bin/tdcr-bench simulate $(PIPELINE_TRACKING)
	$(VENV)/bin/tdcr-bench mdn $(PIPELINE_TRACKING)
	$(VENV)/bin/tdcr-bench plan $(PIPELINE_TRACKING)

# The full validation of P_robot (README): 4 environments x 125 near-contact motions (nominal
# body -2..4 mm from the surface), 200 simulated rollouts each. About 30 min on 2 cores;
# needs `make run`'s models and ../shared/data.
risk-full: $(STAMP)
	$(VENV)/bin/tdcr-risk environments=[cavity,obstacle,collapse,effusion] motions.n_paths=125 \
	  n_rollouts=200 outputs.metrics=reports/risk_full.json outputs.dir=reports/risk_full \
	  $(PIPELINE_TRACKING)

# The planning study (README): every environment, STUDY_TASKS tasks, STUDY_SEEDS optimiser
# seeds per method (finished tasks are cached: a re-run resumes), pooled by tdcr-plan-study
# into reports/plan_study/<objective>.json.
STUDY_ENVS ?= cavity collapse effusion
STUDY_TASKS ?= 20
STUDY_SEEDS ?= 5
STUDY_OBJECTIVE ?= p_robot
plan-study: $(STAMP)
	@for env in $(STUDY_ENVS); do \
	  $(VENV)/bin/tdcr-plan env=$$env tasks.n_tasks=$(STUDY_TASKS) \
	    planner.search.seeds=$(STUDY_SEEDS) planner.search.objective=$(STUDY_OBJECTIVE) \
	    validation.n_rollouts=100 tracking.enabled=false \
	    outputs.dir=reports/plan_study/$(STUDY_OBJECTIVE)/$$env \
	    outputs.metrics=reports/plan_study/$(STUDY_OBJECTIVE)/$$env.json \
	    outputs.cache=.cache/plan_study || exit 1; \
	done
	$(VENV)/bin/tdcr-plan-study $(PIPELINE_TRACKING) objective=$(STUDY_OBJECTIVE) envs="[$(shell echo $(STUDY_ENVS) | tr ' ' ',')]"

clean-outputs:
	rm -rf outputs multirun
