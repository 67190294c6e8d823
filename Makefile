# gatepose: set-up, demo and tests on a fresh clone.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
DEMO_STAMP := $(VENV)/.installed-demo
STAMP := $(VENV)/.installed
say = @echo "[gatepose] $(1)"

.PHONY: demo test test-fast install bench clean

$(BIN)/python:
	$(call say,creating the virtual environment $(VENV))
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip wheel setuptools

# The demo needs the runtime (numpy, OpenCV, ONNX Runtime) and the synth extra (moderngl,
# scikit-image, dask) only: about 750 MB installed, no torch (the train extra is 2-6 GB).
$(DEMO_STAMP): pyproject.toml | $(BIN)/python
	$(call say,installing gatepose + the synth extra for the demo (numpy/scipy/pandas, OpenCV, ONNX Runtime, moderngl; about 750 MB))
	$(BIN)/pip install -q -e ".[synth]"
	touch $(DEMO_STAMP)

$(STAMP): pyproject.toml | $(BIN)/python
	$(call say,installing every extra for the tests: torch + Ultralytics (the train extra; the largest step)$(comma) OpenVINO$(comma) rosbags$(comma) pycocotools)
	# torch comes from the index pip is configured with (here a local wheel); no extra
	# index: download.pytorch.org is not reachable from every machine this runs on.
	$(BIN)/pip install -q -e ".[all]"
	# Ultralytics pulls opencv-python beside opencv-python-headless; both ship cv2.
	# Keep only the headless build so the two never shadow each other.
	$(call say,keeping only opencv-python-headless (Ultralytics pulls the GUI build too))
	$(BIN)/pip uninstall -q -y opencv-python || true
	$(BIN)/pip install -q --force-reinstall --no-deps "opencv-python-headless>=4.9"
	touch $(STAMP)

comma := ,

install: $(STAMP)

# a full install (make install / make test) serves the demo as well
demo: $(if $(wildcard $(STAMP)),$(STAMP),$(DEMO_STAMP))
	$(call say,running the demo: a simulated flight -> detector -> PnP -> map -> report)
	$(BIN)/gatepose demo

# every test (what CI runs); test-fast leaves out the ones marked slow (CPU training,
# Ultralytics' validator, long renders): the quick loop while editing
test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile -m "not slow"

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

clean:
	rm -rf $(VENV) runs .pytest_cache
