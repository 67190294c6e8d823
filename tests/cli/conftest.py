"""Fixtures the CLI tests share with the tests of the packages they drive."""

from tests.train.conftest import tiny_dataset, tiny_sources  # noqa: F401  (pytest fixtures)
