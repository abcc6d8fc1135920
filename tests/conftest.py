"""Session-wide test settings."""

import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def _sb3_logs_in_pytest_tmp(tmp_path_factory):
    """SB3's ``learn`` without a logger makes a folder ``SB3-<date>`` in the system's temp
    dir each time; the tests' go into pytest's own temp dir instead."""
    before = os.environ.get("SB3_LOGDIR")
    os.environ["SB3_LOGDIR"] = str(tmp_path_factory.mktemp("sb3_logs"))
    yield
    if before is None:
        os.environ.pop("SB3_LOGDIR", None)
    else:
        os.environ["SB3_LOGDIR"] = before
