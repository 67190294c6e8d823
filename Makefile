# gatepose: set-up, demo and tests on a fresh clone.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test install bench clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip wheel setuptools
	$(BIN)/pip install -q -e ".[all]"
	# Ultralytics pulls opencv-python beside opencv-python-headless; both ship cv2.
	# Keep only the headless build so the two never shadow each other.
	$(BIN)/pip uninstall -q -y opencv-python || true
	$(BIN)/pip install -q --force-reinstall --no-deps "opencv-python-headless>=4.9"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/gatepose demo

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

clean:
	rm -rf $(VENV) runs .pytest_cache
