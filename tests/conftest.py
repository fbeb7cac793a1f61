"""Shared fixtures: the shipped manifests and a way to edit a manifest's TOML before parsing."""

import copy
import tomllib

import pytest

from tests.helpers import make_run_dir
from vecsim.inputs.manifest import load_manifest, parse_manifest, resolve_config_path


@pytest.fixture(scope="session")
def deployer():
    return load_manifest("deployer")


@pytest.fixture(scope="session")
def deployer_data():
    return tomllib.loads(resolve_config_path("deployer").read_text())


@pytest.fixture
def edited(deployer_data):
    """edited(change) -> Manifest parsed from the reference TOML after ``change(data)``."""

    def build(change):
        data = copy.deepcopy(deployer_data)
        change(data)
        return parse_manifest(data, source="test.toml")

    return build


@pytest.fixture
def run_dir(tmp_path):
    """``make_run_dir`` in the test's own folder."""
    return make_run_dir(tmp_path)
