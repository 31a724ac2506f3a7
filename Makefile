# tablesim: `make demo` sets everything up and generates the demo dataset; `make test` sets up and runs the tests.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: setup demo test lint bench meshes clean

$(STAMP): pyproject.toml constraints.txt
	@command -v ldconfig >/dev/null && ldconfig -p | grep -q 'libEGL.so.1' || { \
	  echo "libEGL not found: installing Mesa EGL (needs root and apt-get)"; \
	  apt-get update -qq && apt-get install -y -qq libegl1 libgl1 libgles2 libegl-mesa0; }
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q torch==2.13.0 -c constraints.txt
	$(BIN)/python -m pip install -q -e '.[dev]' -c constraints.txt
	# robot baxter_mesh: robosuite's mesh files only (--no-deps: its opencv-python clashes with the headless one)
	$(BIN)/python -m pip install -q --no-deps robosuite -c constraints.txt
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	rm -rf data/demo
	$(BIN)/tablesim generate --out data/demo --workers 2
	$(BIN)/tablesim check data/demo
	$(BIN)/tablesim show --preset thesis --seed 0 --out data/preview.png

test: $(STAMP)
	$(BIN)/python -m pytest -n 2 -q

lint: $(STAMP)
	$(BIN)/ruff check src tests tools

bench: $(STAMP)
	$(BIN)/python tools/bench_render.py

meshes: $(STAMP)
	$(BIN)/python tools/make_meshes.py

clean:
	rm -rf $(VENV) data
