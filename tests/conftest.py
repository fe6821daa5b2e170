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
