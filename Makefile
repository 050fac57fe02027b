# loopsieve — the two commands: `make demo` and `make test`.
# Both create .venv when missing, build the Rust core in release mode into it, and run.

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
BIN    := $(VENV)/bin
DEPS   := $(VENV)/.deps-installed
BUILT  := $(VENV)/.built
CARGO_SOURCES := $(shell find crates -name '*.rs' -o -name Cargo.toml) Cargo.toml Cargo.lock pyproject.toml
PY_SOURCES := $(shell find python -name '*.py')
DEMO_OUT ?= out/demo

.PHONY: demo test build lint fmt rust-test py-test wheel-test bench clean

$(PY):
	$(PYTHON) -m venv $(VENV)

$(DEPS): pyproject.toml | $(PY)
	$(PY) -m pip install -q --disable-pip-version-check --upgrade pip
	$(PY) -m pip install -q --disable-pip-version-check "maturin>=1.5,<2" "numpy>=1.22" "typer>=0.9" "rich>=12" \
		"matplotlib>=3.5" "pytest>=7" "ruff>=0.4" "gtsam>=4.2" "evo>=1.20" "dask[distributed]>=2023.1"
	touch $@

$(BUILT): $(DEPS) $(CARGO_SOURCES)
	VIRTUAL_ENV=$(abspath $(VENV)) PATH=$(abspath $(BIN)):$$PATH $(BIN)/maturin develop --release -q
	touch $@

build: $(BUILT)

demo: build
	mkdir -p $(DEMO_OUT)
	$(BIN)/loopsieve datasets
	@echo "--- 50 % false loop closures (the CPS paper's mixed groups, seed 1) in manhattan"
	$(BIN)/loopsieve inject manhattan --scheme mixed --outliers 50% --seed 1 -o $(DEMO_OUT)/manhattan_mixed50.g2o --force
	@echo "--- least squares swallows them; CPS finds and switches them off"
	$(BIN)/loopsieve optimize $(DEMO_OUT)/manhattan_mixed50.g2o --method l2 --max-iterations 20 \
		--labels $(DEMO_OUT)/manhattan_mixed50.labels.json -o $(DEMO_OUT)/manhattan_mixed50_l2.g2o --force -q
	$(BIN)/loopsieve optimize $(DEMO_OUT)/manhattan_mixed50.g2o --method cps --labels $(DEMO_OUT)/manhattan_mixed50.labels.json \
		-o $(DEMO_OUT)/manhattan_mixed50_cps.g2o --json $(DEMO_OUT)/manhattan_mixed50_cps.json \
		--clusters $(DEMO_OUT)/manhattan_mixed50_clusters.txt --force -q
	$(BIN)/loopsieve plot $(DEMO_OUT)/manhattan_mixed50.g2o --method cps --labels $(DEMO_OUT)/manhattan_mixed50.labels.json \
		-o $(DEMO_OUT)/manhattan_mixed50_cps.png --force
	@echo "--- the demo sweep: csail and intel, random and mixed outliers, 10/30/50 %, seeds 1-2, six methods"
	rm -f $(DEMO_OUT)/demo.sqlite
	$(BIN)/loopsieve bench --preset demo --db $(DEMO_OUT)/demo.sqlite --cache $(DEMO_OUT)/cache --jobs 2
	$(BIN)/loopsieve report $(DEMO_OUT)/demo.sqlite -o $(DEMO_OUT)/report --force
	@echo "demo outputs in $(DEMO_OUT)/; open $(DEMO_OUT)/report/index.html"

lint: $(DEPS)
	cargo fmt --all --check
	cargo clippy --workspace --all-targets --release -q -- -D warnings
	$(BIN)/ruff check python tests benchmarks
	$(BIN)/ruff format --check python tests benchmarks

fmt: $(DEPS)
	cargo fmt --all
	$(BIN)/ruff format python tests benchmarks
	$(BIN)/ruff check --fix python tests benchmarks

rust-test:
	cargo test --workspace --release -q

py-test: build
	$(BIN)/pytest -q

# the wheel as a user gets it: built, installed into a fresh venv outside the checkout, smoke-tested
wheel-test: build
	bash tests/wheel_smoke.sh

test: build lint rust-test py-test wheel-test

bench: build
	$(PY) benchmarks/solve.py

clean:
	cargo clean
	rm -rf $(VENV) out
