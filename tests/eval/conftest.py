"""Fixtures of the tiny run (tests/stand_ins.py's TINY_RUN) shared by test_run_resume.py and
test_pool_equals_episode.py."""
import pytest

from omninav_jax.eval import run as run_mod
from stand_ins import stand_in_caption_table, tiny_full_run


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """The uninterrupted tiny run, once per module that asks (consistent stand-in caption embeddings, no
    model load): (config, run output)."""
    yield from tiny_full_run(tmp_path_factory)


@pytest.fixture
def stand_in_captions(monkeypatch):
    """`eval.run.caption_table` replaced by the stand-in table for the test."""
    monkeypatch.setattr(run_mod, "caption_table", stand_in_caption_table)
