"""The shape of the code: layers import downwards only, the core is used through its public API,
and the documented Table 1 is the one the trainer uses."""

import ast
import re
from pathlib import Path

from agents.config import ppo_table

ROOT = Path(__file__).parents[1]
PRIVATE = "generators|kmeans_streams|classify|score|thruster_norm|wheel_norm|inertia|seed|env_mask|measure"
PRIVATE_CORE = re.compile(rf"\._({PRIVATE})\b")


def _modules(*packages):
    for package in packages:
        yield from sorted((ROOT / package).rglob("*.py"))


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
    return names


def test_no_module_outside_the_core_touches_its_private_attributes():
    offenders = [
        f"{path.relative_to(ROOT)}:{n}: {line.strip()}"
        for path in _modules("vecsim", "agents", "eval", "tests")
        if path.name != "core.py" and path.name != "test_layout.py"
        for n, line in enumerate(path.read_text().splitlines(), 1)
        if PRIVATE_CORE.search(line)
    ]
    assert not offenders, "\n".join(offenders)


def test_layers_import_downwards_only():
    """vecsim imports neither agents nor eval; agents does not import eval; nothing in eval
    imports the training command (agents.train), only the modules it is made of."""
    for path in _modules("vecsim"):
        assert not {m for m in _imports(path) if m.split(".")[0] in ("agents", "eval")}, path
    for path in _modules("agents"):
        assert not {m for m in _imports(path) if m.split(".")[0] == "eval"}, path
    for path in _modules("eval"):
        assert "agents.train" not in _imports(path), path


# vecsim's subpackages from the bottom up: each may import only itself and those before it
VECSIM_LAYERS = ["inputs", "physics", "softdtw", "identification", "episodes", "envs"]


def test_vecsim_subpackages_import_downwards_only():
    """inputs -> physics -> softdtw -> identification -> episodes -> envs; every module of vecsim
    lives in one of them, and only envs imports gymnasium or TorchRL."""
    assert {p.name for p in (ROOT / "vecsim").glob("*.py")} == {"__init__.py"}
    assert {p.name for p in (ROOT / "vecsim").iterdir() if (p / "__init__.py").is_file()} == set(
        VECSIM_LAYERS
    )
    for k, layer in enumerate(VECSIM_LAYERS):
        for path in _modules(f"vecsim/{layer}"):
            imports = _imports(path)
            used = {m.split(".")[1] for m in imports if m.startswith("vecsim.")}
            assert used <= set(VECSIM_LAYERS[: k + 1]), (
                path.relative_to(ROOT),
                used - set(VECSIM_LAYERS[: k + 1]),
            )
            if layer != "envs":
                assert not {m.split(".")[0] for m in imports} & {"gymnasium", "torchrl"}, path


def test_importing_the_physics_imports_neither_gymnasium_nor_torchrl():
    import subprocess
    import sys

    probe = (
        "import sys, vecsim.physics.simulate, vecsim.identification.likelihood, vecsim.episodes.calibration; "
        "print(sorted({'gymnasium', 'torchrl'} & set(sys.modules)))"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0 and done.stdout.strip() == "[]", (done.stdout, done.stderr)


def test_python_version_and_no_hdf5_warning():
    """requires-python names the version tomllib needs; no command prints tslearn's h5py warning."""
    import subprocess
    import sys
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert project["project"]["requires-python"] == ">=3.11"
    assert project["tool"]["ruff"]["target-version"] == "py311"
    for module in ("eval.bench.compare_softdtw", "eval.bench", "agents.train"):
        done = subprocess.run(
            [sys.executable, "-m", module, "--help"], capture_output=True, text=True, cwd=ROOT
        )
        assert done.returncode == 0 and "h5py" not in done.stderr, (module, done.stderr)


def test_training_doc_shows_the_ppo_config():
    assert ppo_table() in (ROOT / "docs" / "TRAINING.md").read_text()


def test_every_package_ships_in_the_wheel():
    """pyproject's package list names every folder with an __init__.py under vecsim, agents, eval
    (configs/ ships as vecsim.configs), so that an installed package runs every documented command."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {
        ".".join(init.parent.relative_to(ROOT).parts)
        for top in ("vecsim", "agents", "eval")
        for init in (ROOT / top).rglob("__init__.py")
    }
    assert found <= listed, sorted(found - listed)
    assert "vecsim.configs" in listed and (ROOT / "configs" / "__init__.py").is_file()
