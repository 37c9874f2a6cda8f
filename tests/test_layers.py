"""The package's layering: data flows one way, and each room imports only what it may.

data -> windows -> features -> filters -> predictors -> evaluation -> cli. Every import
of every module (lazy ones inside functions included) is read from the source.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent / "nnrls"

#: layer -> the layers it may import (besides itself)
ALLOWED: dict[str, set[str]] = {
    "_validation": set(),
    "activations": {"_validation"},
    "data": {"_validation"},
    "parameterization": {"data", "_validation"},
    "features": {"data", "parameterization", "activations", "_validation"},
    "gaussian": {"_validation"},
    "filters": {"gaussian", "activations", "_validation"},
    "predictors": {"filters", "features", "data", "gaussian", "_validation"},
    "training": {"features", "parameterization", "data", "_validation"},
    "training_simlpe": {"predictors", "data", "training", "_validation"},  # training: Adam
    "evaluation": {
        "predictors",
        "filters",
        "features",
        "data",
        "gaussian",
        "training",
        "training_simlpe",
        "_validation",
    },
    "bench": {"filters", "_validation"},
    "stonesoup": {"predictors", "data", "_validation"},
}
FREE = {"plotting", "cli", "cli_commands", "cli_user", "demo", "__init__", "__main__"}
MAX_LINES = 500


def layer_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1] if len(parts) > 1 else parts
    return ".".join(parts)


def imports_of(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    mod = module_name(path)
    package = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names if a.name.startswith("nnrls")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
                if node.module is None:
                    out += [f"{target}.{a.name}" for a in node.names]
                else:
                    out.append(target)
            elif node.module and node.module.startswith("nnrls"):
                out.append(node.module)
    return out


MODULES = sorted(p for p in ROOT.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_follow_the_layers(path: Path) -> None:
    mod = module_name(path)
    layer = layer_of(mod)
    if layer in FREE:
        return
    allowed = ALLOWED[layer] | {layer}
    for target in imports_of(path):
        if target == "nnrls":
            pytest.fail(f"{mod} imports the top-level package (and so everything)")
        tl = layer_of(target)
        if tl in ("py",):
            continue
        assert tl in allowed, f"{mod} imports {target} ({tl} is not allowed for {layer})"
        # no private module of another package
        private = [p for p in target.split(".")[1:] if p.startswith("_") and p != "__init__"]
        if private and tl != layer and target != "nnrls._validation":
            pytest.fail(f"{mod} imports the private module {target}")


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_modules_stay_short(path: Path) -> None:
    lines = len(path.read_text().splitlines())
    assert lines <= MAX_LINES, f"{path.name} has {lines} lines"


def test_filters_export_only_filter_objects() -> None:
    import nnrls.filters as filters

    for name in filters.__all__:
        obj = getattr(filters, name)
        assert getattr(obj, "__module__", "").startswith("nnrls.filters"), name
        assert "Predictor" not in name


def test_packages_export_what_a_user_constructs_or_catches() -> None:
    import nnrls.filters as filters
    import nnrls.predictors as predictors

    for module in (filters, predictors):
        for name in module.__all__:
            obj = getattr(module, name)
            # classes (filters, predictors, options, results, errors), constants, the
            # protocol names' type and the function that loads a saved predictor
            user = isinstance(obj, type) or name.isupper()
            assert user or name in ("Protocol", "load_predictor"), name


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_control_characters_in_strings(path: Path) -> None:
    # a "\f" or "\b" in a docstring that should have been raw (r"""...""")
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            bad = [c for c in "\f\b\a\v\r" if c in node.value]
            assert not bad, f"line {node.lineno}: {bad!r} (use a raw string)"
