# Set-up and entry points. Every target creates .venv on first use, so a fresh
# clone needs only `make demo` or `make test`.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TORCH ?= 2.13.0
TORCH_CPU_INDEX ?= https://download.pytorch.org/whl/cpu

.PHONY: demo sim test bench docs reproduce clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# torch first, so the project's torch range is already satisfied: the small CPU wheel from
	# PyTorch's CPU index (one short try, no retries), else the default index (on machines
	# with a local wheel that is the CPU build; on others PyPI's CUDA build).
	$(BIN)/pip install --quiet --timeout 5 --retries 0 torch==$(TORCH) --index-url $(TORCH_CPU_INDEX) \
	  || $(BIN)/pip install --quiet torch==$(TORCH)
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/copilot demo

sim: $(STAMP)
	$(BIN)/copilot sim

test: $(STAMP) chromium
	$(BIN)/python -m pytest -q --durations=25

# The dashboard's browser test drives Debian's chromium: install it where we may (root with
# apt-get); elsewhere tests/test_dashboard.py skips and says why.
.PHONY: chromium
chromium:
	@command -v chromium >/dev/null || [ "$$(id -u)" != 0 ] || ! command -v apt-get >/dev/null || \
	  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium; } || \
	  echo "could not install chromium: tests/test_dashboard.py will skip"

# The documentation site, strict: a broken internal link or anchor fails the build.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

# The offline pipeline from nothing: data -> HSMM labels -> bundle -> evaluation, into
# runs/reproduce/ (never over the shipped bundle). QUICK=1: the same chain, small (a few minutes):
# task A once per pilot, a short HSMM fit, and the trainer's and the evaluation's --quick.
REPRODUCE ?= runs/reproduce
ifeq ($(QUICK),1)
DATA_SIZE := --datasets expert novice --tasks A --runs 1
HSMM_SIZE := --datasets expert novice --chains 1 --max-states 10 --min-sweeps 5 --max-sweeps 5
STEP_SIZE := --quick
else
HSMM_SIZE := --datasets expert novice progressive uneven
endif

reproduce: $(STAMP)
	$(BIN)/copilot data generate --out $(REPRODUCE)/data $(DATA_SIZE)
	$(BIN)/copilot train hsmm --data $(REPRODUCE)/data $(HSMM_SIZE)
	$(BIN)/copilot train all --data $(REPRODUCE)/data --out $(REPRODUCE)/skills --bundle $(REPRODUCE)/bundle \
	  $(STEP_SIZE)
	$(BIN)/copilot eval all --bundle $(REPRODUCE)/bundle --out $(REPRODUCE)/eval $(STEP_SIZE)
	@echo "reproduced into $(REPRODUCE)/:"
	@echo "  datasets        $(REPRODUCE)/data/*.parquet"
	@echo "  HSMM labels     $(REPRODUCE)/data/*.labels.parquet, $(REPRODUCE)/data/hsmm/"
	@echo "  training run    $(REPRODUCE)/skills/ (metrics.json, losses, confusion matrix)"
	@echo "  bundle          $(REPRODUCE)/bundle/ (copilot demo --bundle $(REPRODUCE)/bundle)"
	@echo "  evaluation      $(REPRODUCE)/eval/report.md"

bench: $(STAMP)
	for b in bench/*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
