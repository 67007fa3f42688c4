"""The import rules of docs/architecture.md, checked on the source (every import statement,
those inside functions too, followed transitively) and in a fresh interpreter; the packaging
and the module map that describe the tree."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import tomllib
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
OURS = ("service", "training")

LAYERS = {
    "service.core": {"service.core"},
    "service.perception": {"service.core", "service.perception"},
    "service.api": {"service.core", "service.api"},
    "service.grasping": {"service.core", "service.perception", "service.api", "service.grasping"},
    "service.client": {"service.core", "service.api", "service.client"},
    "service.records": {"service.core", "service.api", "service.grasping", "service.records"},
    "service.console": {
        "service.core",
        "service.perception",
        "service.api",
        "service.grasping",
        "service.records",
        "service.console",
    },
    "service.serve": {
        "service.core",
        "service.perception",
        "service.api",
        "service.grasping",
        "service.client",
        "service.records",
        "service.console",
        "service.serve",
    },
}
"""Which parts of the service each layer may import (docs/architecture.md)."""


SIMULATED_PICKS = {
    "training.eval.pick_judge",
    "training.eval.picks",
    "training.eval.clearing",
    "training.eval.pickable",
}
"""The evaluation modules that lift or drop parts in MuJoCo: the only ones of training/eval that
may pull it in (docs/architecture.md)."""


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@cache
def _modules() -> dict[str, Path]:
    """Our modules, as the repository holds them (not build leftovers git ignores)."""
    listed = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "--", *OURS],
        capture_output=True, text=True, check=True, cwd=ROOT,
    ).stdout.split()  # fmt: skip
    paths = [ROOT / f for f in listed if f.endswith(".py") and (ROOT / f).exists()]
    return {_module_name(p): p for p in paths if "pb" not in p.relative_to(ROOT).parts}


@cache
def _imports(module: str) -> frozenset[str]:
    """Every module an import statement of `module` names (absolute names)."""
    names = set()
    for node in ast.walk(ast.parse(_modules()[module].read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return frozenset(n for n in names if n in _modules() or n.split(".")[0] not in OURS)


def _closure(start: str) -> set[str]:
    """`start` and every module it imports, directly or through our own modules."""
    seen, todo = set(), [start]
    while todo:
        module = todo.pop()
        if module in seen:
            continue
        seen.add(module)
        if module in _modules():
            todo.extend(_imports(module))
    return seen


def _roots(modules: set[str]) -> set[str]:
    return {m.split(".")[0] for m in modules}


def _within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def test_the_source_is_where_the_rules_look():
    assert {"service.core.scene", "service.client", "training.gcn.deepgcn"} <= set(_modules())
    assert "open3d" in _roots(_closure("service.perception.pointcloud"))  # the check can fail


def test_service_never_imports_training():
    offenders = {
        m: sorted(i for i in _imports(m) if _within(i, "training"))
        for m in _modules()
        if _within(m, "service")
    }
    assert not {m: i for m, i in offenders.items() if i}


@pytest.mark.parametrize("layer", sorted(LAYERS))
def test_each_layer_imports_only_those_below_it(layer):
    allowed = LAYERS[layer]
    wrong = {}
    for module in _modules():
        if not _within(module, layer):
            continue
        bad = [
            i
            for i in _imports(module)
            if _within(i, "service") and not any(_within(i, a) for a in allowed)
        ]
        if bad:
            wrong[module] = sorted(bad)
    assert not wrong


@pytest.mark.parametrize(
    ("packages", "forbidden"),
    [
        (("service.api", "service.client"), {"open3d", "onnxruntime", "torch"}),
        (("service.core",), {"open3d", "onnxruntime", "torch"}),
        (("service",), {"torch", "mujoco", "training"}),
        (("training.gcn", "training.eval", "training.fcn"), {"mujoco"}),
    ],
)
def test_what_a_package_pulls_in(packages, forbidden):
    pulled = {}
    for module in _modules():
        if module in SIMULATED_PICKS:
            continue
        if any(_within(module, p) for p in packages):
            reached = _roots(_closure(module)) & forbidden
            if reached:
                pulled[module] = sorted(reached)
    assert not pulled


def test_an_integrator_importing_the_client_loads_no_heavy_library():
    code = (
        "import sys, service.client, service.api.schemas, service.api.proto_convert, "
        "service.core.config, service.core.scene, service.core.errors, service.core.geometry; "
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'open3d', 'onnxruntime', "
        "'torch', 'mujoco', 'training'}))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.strip() == "[]", out.stdout


def test_the_training_distribution_lists_every_training_package():
    config = tomllib.loads((ROOT / "training" / "pyproject.toml").read_text())
    listed = set(config["tool"]["setuptools"]["packages"])
    on_disk = {_module_name(p) for p in _modules().values() if p.name == "__init__.py"}
    on_disk = {m for m in on_disk if _within(m, "training")}
    assert listed == on_disk


def test_the_images_commands_are_the_services_own():
    """The Docker image installs the root distribution from the folders it copies: each of its
    commands must live there and need nothing the image lacks."""
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    copied = re.findall(r"^COPY (\S+)", (ROOT / "Dockerfile").read_text(), re.M)
    for command, target in scripts.items():
        module = target.split(":")[0]
        assert module.split(".")[0] in copied, command
        assert not _roots(_closure(module)) & {"torch", "mujoco", "training"}, command


def test_the_module_map_names_every_module():
    """README's module map and docs/architecture.md name every package and module."""
    readme = (ROOT / "README.md").read_text()
    tree = readme[readme.index("## Where things are") :]
    tree = tree[: tree.index("\n## ", 4)]
    architecture = (ROOT / "docs" / "architecture.md").read_text()
    for module, path in _modules().items():
        name = path.parent.name + "/" if path.name == "__init__.py" else path.stem
        assert name in tree, f"README's module map does not name {module}"
        if path.name == "__init__.py":
            assert module.replace(".", "/") in architecture, f"docs/architecture.md: {module}"
