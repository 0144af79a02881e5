# relight: `make run` (the app on the bundled sample) and `make test` set everything up on a fresh machine.
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP   = $(VENV)/.relight-installed

.PHONY: run test test-fast bench model docs wheel-check clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# `make run` opens the desktop app on the bundled sample portrait (IMAGE=photo.jpg opens that instead).
run: $(STAMP)
	$(VENV)/bin/relight-app $(IMAGE)

# The suite on every core (pytest-xdist, JOBS=auto: a worker a core, each with one BLAS thread). A test
# file's tests stay on one worker (--dist loadgroup; tests/conftest.py groups by file, and the files that share
# a session fixture's solves by name), so module- and session-scoped solves are made once.
# The 3-subject test model is built once into ~/.cache/relight-tests (tests/model_cache.py).
JOBS ?= auto
test: $(STAMP)
	$(VENV)/bin/lint-imports
	$(PY) -m pytest -q -n $(JOBS) --dist loadgroup

# The inner loop, <= 60 s: the suite less the tests marked slow (whole solves, processes, the wheel).
test-fast: $(STAMP)
	$(PY) -m pytest -q -n $(JOBS) --dist loadgroup -m "not slow"

# Each benchmark prints its figures and writes benchmarks/results/NAME.json; the leave-subjects-out
# fold models are cached in benchmarks/cache/ (recognition + transfer + invariance take ~30 min or more
# the first time: every Yale B photo is decomposed with both methods).
bench: $(STAMP)
	$(PY) benchmarks/model_build.py --out benchmarks/cache/face_model.npz
	$(PY) benchmarks/fit_synthetic.py
	$(PY) benchmarks/landmarks.py
	$(PY) benchmarks/timing.py
	$(PY) benchmarks/photos.py
	$(PY) benchmarks/portraits.py
	$(PY) benchmarks/render.py
	$(PY) benchmarks/recognition.py
	$(PY) benchmarks/transfer.py
	$(PY) benchmarks/stress.py
	$(PY) benchmarks/invariance.py
	$(PY) benchmarks/startup.py
	$(PY) benchmarks/responsiveness.py
	$(PY) benchmarks/seams.py
	$(PY) benchmarks/structure.py
	$(PY) benchmarks/profile.py
	$(PY) benchmarks/batch.py

# Rebuild the shipped model from ../shared/data/CroppedYale and ../shared/data/ict-facekit (deterministic).
model: $(STAMP)
	$(VENV)/bin/relight model build -o resources/face_model.npz --overwrite

# The documentation site (mkdocs.yml, docs/): the results page regenerated from benchmarks/results/*.json,
# then built with --strict into site/ (a broken link, anchor or API reference fails it; nothing is fetched).
DOCS_STAMP = $(VENV)/.relight-docs-installed

$(DOCS_STAMP): $(STAMP) pyproject.toml
	$(PY) -m pip install --quiet -e '.[docs]'
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	$(PY) benchmarks/results_tables.py
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict -d site

clean:
	rm -rf build dist *.egg-info out site
