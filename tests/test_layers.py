"""The package's layers only point down: parse every import of every module under ``hogan/``.

utils < render, hand, objects < data, models, losses, metrics < pipeline, config < inference,
training < apps (the tools and their CLIs). A module may import its own layer and the layers
below; nothing outside ``hogan/training`` and ``hogan/apps`` imports ``hogan.training``.
Imports inside functions count as much as those at the top of a file.
"""
import ast
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = os.path.join(ROOT, "hogan")

LAYERS = {
    "hogan": 0, "hogan.utils": 0,
    "hogan.render": 1, "hogan.hand": 1, "hogan.objects": 1,
    "hogan.data": 2, "hogan.models": 2, "hogan.losses": 2, "hogan.metrics": 2,
    "hogan.pipeline": 3, "hogan.config": 3,
    "hogan.inference": 4, "hogan.training": 4,
    "hogan.apps": 5,
}
TRAINING_USERS = ("hogan.training", "hogan.apps")


def layer_of(module: str) -> int:
    """Layer of a ``hogan`` module: its longest prefix in :data:`LAYERS` (KeyError if none)."""
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        key = ".".join(parts[:n])
        if key in LAYERS:
            return LAYERS[key]
    raise KeyError(module)


def hogan_imports(source: str, module: str):
    """``(line, imported module)`` of every ``hogan`` import in ``source`` (relative ones resolved)."""
    out = []
    package = module if module.endswith("__init__") else module.rsplit(".", 1)[0]
    package = package.replace(".__init__", "")
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "hogan"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name.split(".")[0] != "hogan":
                continue
            if name == "hogan":  # from hogan import data -> hogan.data
                out += [(node.lineno, f"hogan.{a.name}") for a in node.names]
            else:
                out.append((node.lineno, name))
    return out


def violations(source: str, module: str):
    """Messages for every upward import of ``module`` (given as its source)."""
    bad = []
    here = layer_of(module)
    for line, name in hogan_imports(source, module):
        if name == "hogan.__version__":
            continue
        try:
            there = layer_of(name)
        except KeyError:
            bad.append(f"{module}:{line} imports {name}, which is in no layer (add it to LAYERS)")
            continue
        if there > here:
            bad.append(f"{module}:{line} (layer {here}) imports {name} (layer {there}): an upward import")
        if name.startswith("hogan.training") and not module.startswith(TRAINING_USERS):
            bad.append(f"{module}:{line} imports {name}: only hogan.training itself and the apps may")
    return bad


def _modules():
    for folder, _, files in os.walk(PACKAGE):
        for f in sorted(files):
            if f.endswith(".py"):
                path = os.path.join(folder, f)
                rel = os.path.relpath(path, ROOT)[:-3].replace(os.sep, ".")
                yield path, rel


def test_every_module_is_in_a_layer():
    missing = []
    for _, module in _modules():
        try:
            layer_of(module)
        except KeyError:
            missing.append(module)
    assert not missing, f"modules in no layer: {missing}"


def test_no_module_imports_upward():
    bad = []
    for path, module in _modules():
        with open(path) as fh:
            bad += violations(fh.read(), module)
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("source, module, expect", [
    ("from hogan.pipeline import GeometryPipeline", "hogan.data.synthetic", "upward"),
    ("def f():\n    from hogan.training.checkpoint import load_export\n", "hogan.inference", "only hogan.training"),
    ("import hogan.apps.common", "hogan.models.generator", "upward"),
    ("from .. import pipeline", "hogan.data.factory", "upward"),
    ("from hogan.render.surface import SurfaceMaps", "hogan.pipeline", None),
    ("from hogan.training.checkpoint import load_export", "hogan.apps.common", None),
    ("from hogan.utils.io import atomic_write_bytes", "hogan.utils.image", None),
])
def test_the_checker_catches_upward_imports(source, module, expect):
    found = violations(source, module)
    if expect is None:
        assert found == []
    else:
        assert len(found) == 1 and expect in found[0], found
