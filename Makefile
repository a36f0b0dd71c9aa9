# p2dx-fusion: `make test` and `make demo` work on a fresh clone (they create .venv first).
# The viz, ros and ros2 extras are installed for the tests; `p2dx demo` itself runs without them.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: test test-pure lint demo install bench fuzz clean interop

# the C sources too: an edited extension is rebuilt by the next install
$(STAMP): pyproject.toml p2dx_maps/_raycast.c sim_device/_steps.c sim_device/_emulator.c \
		p2dx_bridge/_framing.c \
		fusion_runtime/fusion/_cycle.c p2dx_records/pyfloat.h p2dx_records/records.h
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,bench,viz,ros,ros2]'
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest tests

# every C twin's Python reference (P2DX_PURE_PYTHON=1): the same results, bit for bit
test-pure: $(STAMP)
	P2DX_PURE_PYTHON=1 $(PY) -m pytest -q tests/bridge tests/sim tests/fusion tests/maps tests/runtime

# ruff (pyflakes, pycodestyle, isort, bugbear, pyupgrade) over the tree; mypy over the packages,
# with the protocol and the paper's core held to --strict.
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy
	$(VENV)/bin/mypy --strict p2dx_records p2dx_bridge fusion_runtime/fusion
# Opt-in: real ARIA and AMRISim builds, found through ARIA / AMRISIM / LD_LIBRARY_PATH as
# ../shared/interop/build.sh prints them (docs/interop.md). Without them every test skips.
interop: $(STAMP)
	$(PY) -m pytest -m interop -rs -p no:cacheprovider tests/interop

demo: $(STAMP)
	$(VENV)/bin/p2dx demo

bench: $(STAMP)
	$(VENV)/bin/p2dx bench

fuzz: $(STAMP)
	$(PY) -m p2dx_benchmarks.fuzz_decoders --frames 1000000

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .hypothesis
	rm -f p2dx_maps/_raycast*.so sim_device/_steps*.so sim_device/_emulator*.so p2dx_bridge/_framing*.so \
		fusion_runtime/fusion/_cycle*.so
