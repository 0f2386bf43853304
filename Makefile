# Two commands set up everything on a fresh machine with Python 3.11 and make.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint typecheck bench clean image study-e4 study-rigidity study-rigidity-page

$(STAMP): pyproject.toml constraints.txt
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (or make PYTHON=python3)"; exit 2; }
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/shapeform demo $(DEMO)

test: $(STAMP)
	$(BIN)/python -m pytest -n 2 --dist loadscope --timeout=300 tests

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/python .ci/typecheck.py

bench: $(STAMP)
	$(BIN)/python benchmarks/run.py

# Research outside the installed package (studies/README.md): each rewrites its page under
# docs/. Run on a quiet machine; STUDY='--workers 1' (say) passes flags on.
study-e4: $(STAMP)
	$(BIN)/python -m studies.e4 scenarios/paper-e4.toml --out docs/e4 $(STUDY)

# Both studies of docs/RIGIDITY.md, each then the page (the page gives their last run
# times: 0.3 and 21.3 min on 2 workers).
study-rigidity: $(STAMP)
	$(BIN)/python -m studies.rigidity rigid $(STUDY)
	$(BIN)/python -m studies.rigidity topology $(STUDY)

# docs/RIGIDITY.md and its figures from the data files alone (seconds).
study-rigidity-page: $(STAMP)
	$(BIN)/python -m studies.rigidity page

# The image of every Python service (Dockerfile). Offline when deploy/wheels/ holds the
# wheels (deploy/download-wheels.sh, run where the package index is reachable), from the
# package index otherwise; BASE_IMAGE=... replaces python:3.11-slim (a local image).
DOCKER ?= docker
IMAGE ?= shapeform:$(shell sed -n 's/^__version__ = "\(.*\)"/\1/p' shapeform/__init__.py)
image:
	$(DOCKER) build $(if $(BASE_IMAGE),--build-arg BASE_IMAGE=$(BASE_IMAGE)) -t $(IMAGE) .

clean:
	rm -rf $(VENV) runs .pytest_cache
