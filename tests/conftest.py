"""Shared fixtures of the pipeline tests: an isolated results directory and campaign files."""
from __future__ import annotations

import textwrap

import pytest


@pytest.fixture
def results(tmp_path, monkeypatch):
    """A fresh results directory (also exported as $ELECTROSTRICTION_RESULTS)."""
    d = tmp_path / "results"
    monkeypatch.setenv("ELECTROSTRICTION_RESULTS", str(d))
    return d


@pytest.fixture
def write_campaign(tmp_path):
    """write_campaign(text, name="c") -> path of a campaign YAML file in tmp_path."""
    def write(text: str, name: str = "c"):
        path = tmp_path / f"{name}.yaml"
        path.write_text(textwrap.dedent(text))
        return path
    return write


@pytest.fixture(autouse=True)
def _restore_pipeline_logger():
    """Undo what a test's in-process CLI call or configure_logging did to the "pipeline" logger.

    Both attach a stderr handler and stop propagation; left in place, a later test's caplog (on
    the root logger) sees nothing and the handler writes to pytest's closed capture stream.
    """
    import logging
    logger = logging.getLogger("pipeline")
    saved = (list(logger.handlers), logger.propagate, logger.level)
    yield
    logger.handlers[:] = saved[0]
    logger.propagate, logger.level = saved[1], saved[2]
