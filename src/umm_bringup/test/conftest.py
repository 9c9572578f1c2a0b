"""Fixtures of umm_bringup's tests."""
import pytest


@pytest.fixture
def no_start(monkeypatch):
    """The launcher may plan and validate, but starting any process fails the test."""
    from umm_bringup import launcher

    def refuse(*a, **k):
        raise AssertionError("a process was started")
    monkeypatch.setattr(launcher, "NodeProcess", refuse)
    monkeypatch.setattr(launcher, "GraphWatcher", refuse)
