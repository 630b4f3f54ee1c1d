"""The checks of scripts/check_env_conventions.py (issue 26's "Done when") as tests, against the
real environment and real SUMO."""

from __future__ import annotations

import pytest

from scripts import check_env_conventions as C


@pytest.fixture(scope="module")
def warm(tmp_path_factory):
    return str(tmp_path_factory.mktemp("warm"))


@pytest.mark.parametrize("name,check", C.CHECKS, ids=[n for n, _ in C.CHECKS])
def test_convention(name, check, warm):
    check(warm)


def test_subproc_vec_env_with_spawn_and_the_module_prefixed_id(warm):
    """spawn workers import nothing of the main script: the "mpcformer:" id imports the package."""
    C.check_subproc_vec_env(warm, start_method="spawn")

