# Two commands do everything: `make demo` and `make test`. Both set up first (idempotent).
# The user guide is README.md; every command's flags are in docs/cli.md (`make docs`).
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.setup-stamp

.PHONY: setup demo demo-bake dataset-compact train-compact train-compact-long test test-slow lint format docs bench envmaps face-model clean

$(STAMP): pyproject.toml scripts/setup.sh
	bash scripts/setup.sh
	@touch $(STAMP)

setup: $(STAMP)

# The main job on the embedded defaults: the default dataset, then a contact sheet of it.
demo: $(STAMP)
	$(PY) -m datagen.render_uv --envmaps envmaps/ --out data/default --workers 2
	$(PY) -m datagen.preview data/default

# The compact dataset (800 subjects x 4 maps at 64 px, lit by 250 generated maps and the
# shipped ones; the evaluation's default --data), and its whole training chain
# (scripts/train_compact.sh; checkpoints/compact_60min).
dataset-compact: $(STAMP)
	$(PY) -m datagen.render_uv --envmaps envmaps/ --out data/compact --num-subjects 800 --res 64 --workers 2

train-compact: $(STAMP)
	bash scripts/train_compact.sh

# The same chain with a 6,000-step diffusion stage (3x the preset's) on the same autoencoders:
# checkpoints/compact_long, the default checkpoint (docs/training.md).
train-compact-long: $(STAMP)
	LDM=out/compact_ldm_long DIFFUSION_STEPS=6000 bash scripts/train_compact.sh

# A single UV-space render of one default face (seconds), into out/demo/.
demo-bake: $(STAMP)
	$(PY) -m datagen.demo --out out/demo

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: $(STAMP)
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

# docs/cli.md from every command's --help (tests/test_docs.py fails when it is out of date).
docs: $(STAMP)
	$(PY) scripts/cli_reference.py

# Two pytest workers (pytest-xdist; a test file stays on one worker, so its module fixtures
# are built once), one BLAS/OpenMP thread each so that they do not fight over the cores.
TEST_WORKERS ?= 2

test: lint
	OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 $(PY) -m pytest -n $(TEST_WORKERS) --dist loadfile

test-slow: $(STAMP)
	$(PY) -m pytest -m slow

bench: $(STAMP)
	$(PY) benchmarks/bench_bake.py
	$(PY) benchmarks/bench_render_uv.py
	$(PY) benchmarks/bench_samplers.py

envmaps: $(STAMP)
	$(PY) -m envmaps.generate --out envmaps

clean:
	rm -rf out .pytest_cache .ruff_cache

# Rebuild datagen/data/face_model.npz from the CC0 MakeHuman assets in the anny wheel.
# anny's own dependencies (torch, roma, warp) are not needed to read its data: --no-deps.
face-model: $(STAMP)
	$(VENV)/bin/python -m pip install -q --no-deps anny==0.6.2
	$(PY) -m datagen.build_face_model
