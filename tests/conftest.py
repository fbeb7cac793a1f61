"""Shared fixtures: the shipped manifests and a way to edit a manifest's TOML before parsing."""

import copy

import pytest
import tomllib

from vecsim.manifest import load_manifest, parse_manifest, resolve_config_path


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
