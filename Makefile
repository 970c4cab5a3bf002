# Two commands do everything on a fresh machine (Python 3.10+):
#   make demo   - install into .venv (first time) and run the main job
#   make test   - install into .venv (first time) and run the whole test suite on 2 workers
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test bench install clean

$(STAMP): pyproject.toml requirements-lock.txt
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c requirements-lock.txt -e '.[test]'
	$(PY) -c "import torchrl._torchrl, taichi, torchrl_fluid.sim" >/dev/null
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	rm -rf demo_output
	$(PY) recipes/train.py experiment=demo hydra.run.dir=demo_output

test: $(STAMP)
	$(PY) -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder

bench: $(STAMP)
	$(PY) benchmarks/sim2d.py

clean:
	rm -rf $(VENV) demo_output .pytest_cache
