"""Shared fixtures: the command line in this process (:mod:`helpers.cli`), and an empty code
cache for a module that must derive its systems from nothing. The helpers, the
independent references and the fixture plugin are packages under tests/, on the path by
pytest's ``pythonpath`` setting (pyproject.toml)."""

import os

import pytest

from helpers.cli import run_cli

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="module")
def fresh_code_cache(tmp_path_factory):
    """An empty code cache for a module (``pytestmark = pytest.mark.usefixtures(...)``):
    its systems are derived, generated and compiled from nothing."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("REDUCED_MODEL_CACHE", str(tmp_path_factory.mktemp("reduced_model_cache")))
        yield


@pytest.fixture
def cli():
    return run_cli
