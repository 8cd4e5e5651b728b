# The two commands of the README: `make repro` and `make test`. Both create or update .venv
# from requirements.lock (pinned) and are idempotent. PROFILE=quick|standard|paper sets the size
# profile in params.yaml first (default: leave it as it is; the committed one is standard).
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
PROFILE ?=
CASE    ?= ce150

.PHONY: repro test venv clean-venv bench study peers-venv

venv: $(STAMP)

$(STAMP): requirements.lock pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	@touch $(STAMP)

PROFILES := quick standard paper
CASES    := ce150 benchmarks flight
# each case's params file and DVC pipeline (docs/benchmarks.md, docs/flight.md)
PARAMS_ce150      := params.yaml
PIPELINE_ce150    :=
PARAMS_benchmarks := cases/benchmarks/params.yaml
PIPELINE_benchmarks := cases/benchmarks/dvc.yaml
PARAMS_flight     := cases/flight/params.yaml
PIPELINE_flight   := cases/flight/dvc.yaml

repro: $(STAMP)
	@case " $(PROFILES)  " in *" $(PROFILE) "*) ;; *) echo "make repro: PROFILE=$(PROFILE): expected one of $(PROFILES)"; exit 2;; esac
	@case " $(CASES) " in *" $(CASE) "*) ;; *) echo "make repro: CASE=$(CASE): expected one of $(CASES) (manipulator arrives with a later issue)"; exit 2;; esac
	$(if $(PROFILE),$(BIN)/python -m pipeline.profile $(PARAMS_$(CASE)) $(PROFILE))
	PATH="$(abspath $(BIN)):$$PATH" DVC_NO_ANALYTICS=1 $(BIN)/dvc repro $(PIPELINE_$(CASE))

# The validation study (docs/validation.md): record -> validate for every truth x seed of
# studies/ce150.yaml (work in studies/runs/, resumable), then reports/metrics/study.json and the report.
study: $(STAMP)
	PATH="$(abspath $(BIN)):$$PATH" DVC_NO_ANALYTICS=1 $(BIN)/dvc repro tune
	PATH="$(abspath $(BIN)):$$PATH" $(BIN)/python -m pipeline.stages.study params.yaml studies/ce150.yaml studies/runs reports/metrics/study.json --tuned models/tuned.json
	PATH="$(abspath $(BIN)):$$PATH" DVC_NO_ANALYTICS=1 $(BIN)/dvc repro report

# one pytest worker per usable CPU (pytest-xdist): 8 min instead of 14 on the 2-core VM
test: $(STAMP)
	PATH="$(abspath $(BIN)):$$PATH" DVC_NO_ANALYTICS=1 $(BIN)/python -m pytest -q -n auto

BENCHES ?= ingest ekf tuning

bench: $(STAMP)
	set -e; for b in $(BENCHES); do $(BIN)/python benchmarks/$$b.py $(if $(QUICK),--quick,); done

# The peers of benchmarks/sysid_peers.py (deepSI, SysIdentPy) in their own environment: they pin
# older nonlinear-benchmarks and numpy than rigtwin (benchmarks/peers-requirements.txt).
peers-venv: .venv-peers/.installed

.venv-peers/.installed: benchmarks/peers-requirements.txt
	@test -x .venv-peers/bin/python || $(PYTHON) -m venv .venv-peers
	.venv-peers/bin/python -m pip install --quiet -r benchmarks/peers-requirements.txt
	@touch $@

clean-venv:
	rm -rf $(VENV)
