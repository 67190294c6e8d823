# The thesis' pipeline: gatepose map/bag process/bench speed ... -c thesis
# Mapper: Algorithms 1-2 of the thesis (``paper``); corners straight from the detector.
# Reproduces the thesis columns of docs/results.md (see the command beside each table).
refine:
  mode: none
mapper:
  kind: paper
