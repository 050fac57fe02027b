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

.PHONY: demo test build lint fmt rust-test py-test bench clean

$(PY):
	$(PYTHON) -m venv $(VENV)

$(DEPS): pyproject.toml | $(PY)
	$(PY) -m pip install -q --disable-pip-version-check --upgrade pip
	$(PY) -m pip install -q --disable-pip-version-check "maturin>=1.5,<2" "numpy>=1.22" "typer>=0.9" "rich>=12" \
		"pytest>=7" "ruff>=0.4" "gtsam>=4.2" "evo>=1.20"
	touch $@

$(BUILT): $(DEPS) $(CARGO_SOURCES)
	VIRTUAL_ENV=$(abspath $(VENV)) PATH=$(abspath $(BIN)):$$PATH $(BIN)/maturin develop --release -q
	touch $@

build: $(BUILT)

demo: build
	mkdir -p $(DEMO_OUT)
	$(BIN)/loopsieve datasets
	$(BIN)/loopsieve info manhattan
	@echo "--- least squares on the clean graph"
	$(BIN)/loopsieve optimize manhattan -o $(DEMO_OUT)/manhattan.g2o --json $(DEMO_OUT)/manhattan.json \
		--tum $(DEMO_OUT)/manhattan.tum --force
	@echo "--- 30 % false loop closures (the CPS paper's mixed groups, seed 1)"
	$(BIN)/loopsieve inject manhattan --scheme mixed --outliers 30% --seed 1 -o $(DEMO_OUT)/manhattan_mixed30.g2o --force
	@echo "--- least squares swallows them; robust back-ends switch them off"
	for m in l2 dcs sc; do \
		$(BIN)/loopsieve optimize $(DEMO_OUT)/manhattan_mixed30.g2o --method $$m --labels $(DEMO_OUT)/manhattan_mixed30.labels.json \
			-o $(DEMO_OUT)/manhattan_mixed30_$$m.g2o --json $(DEMO_OUT)/manhattan_mixed30_$$m.json --force -q || exit 1; \
	done
	$(BIN)/loopsieve optimize sphere2500 -o $(DEMO_OUT)/sphere2500.g2o --json $(DEMO_OUT)/sphere2500.json --force
	@echo "demo outputs in $(DEMO_OUT)/"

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

test: build lint rust-test py-test

bench: build
	$(PY) benchmarks/solve.py

clean:
	cargo clean
	rm -rf $(VENV) out
