"""The package's architecture, checked on its source (docs/architecture.md draws it).

- Layers: each module imports only modules of the layers below its own; so there is no cycle.
- No deferred import of the package's own modules (a function-level import hides a cycle),
  except the recording (Rerun), which the CLI loads only when it writes one.
- The kind of part is asked only where parts are defined (``isinstance(..., Sphere)``).
- Scenario keys are read only in the config layer.
- Loading a scenario file does not load MuJoCo, and ``allscan run`` loads no library it does
  not need for the default scenario (trimesh, Rerun, Embree, dm_env).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).parents[1] / "allscan_sim"
# Bottom to top. A module may import any module of a lower layer, none of its own or above.
LAYERS: list[set[str]] = [
    {"errors"},
    {"transforms", "kinematics", "config", "limits", "errormodel", "fanuc_ls", "setcover", "tour"},
    {"cloud", "scanner", "embree", "closest", "robot", "motion"},
    {"fitting", "robot_mjcf", "decompose", "quality"},
    {"surfaces"},
    {"paths", "workcell", "coverage", "deviation"},
    {"occluders"},
    {"raycast", "planning"},
    {"scanning", "estimate", "program", "export", "passplan"},
    {"metrics", "acceptance"},
    {"checks"},
    {"job"},
    {"scenario"},
    {"pipeline"},
    {"report"},
    {"picture"},
    {"junit"},
    {"outputs"},
    {"record"},
    {"env.environment"},
    {"env.replay"},
    {"env"},
    {"viewer"},
    {"study"},
    {"engine", "results"},
    {"studyplots", "optimize"},
    {"sweep"},
    {"workspace"},
    {"cli"},
    {"__main__", "__init__"},
]
# (importer, imported): Rerun only when a recording is made; http.server only for `allscan view`
DEFERRED_ALLOWED = {("cli", "record"), ("cli", "viewer"), ("study", "record")}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(parts[:-1]) if parts[-1] == "__init__" and len(parts) > 1 else ".".join(parts)


def modules() -> dict[str, ast.Module]:
    return {module_name(p): ast.parse(p.read_text()) for p in sorted(PACKAGE.rglob("*.py"))}


def internal_imports(name: str, tree: ast.Module) -> list[tuple[str, bool]]:
    """(imported package module, deferred?) for each import of one by module ``name``; imports
    under ``if TYPE_CHECKING:`` are for the type checker only and do not count."""
    is_package = (PACKAGE / name.replace(".", "/") / "__init__.py").is_file()
    package = name.split(".") if is_package and name != "__init__" else name.split(".")[:-1]
    top_level = {id(node) for node in tree.body}
    typing_only = {
        id(n)
        for node in tree.body
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
        for n in ast.walk(node)
    }
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.ImportFrom) or id(node) in typing_only:
            continue
        if node.level:  # relative: from .x import y / from . import x / from .. import x
            base = package[: len(package) - node.level + 1]
        elif (node.module or "").split(".")[0] == "allscan_sim":
            base, node.module = [], ".".join(node.module.split(".")[1:]) or None
        else:
            continue
        targets = (
            [".".join([*base, *node.module.split(".")])]
            if node.module
            else [".".join([*base, alias.name]) for alias in node.names]
        )
        found += [(target, id(node) not in top_level) for target in targets]
    return found


LAYER_OF = {name: level for level, names in enumerate(LAYERS) for name in names}


def test_every_module_has_a_layer():
    assert set(modules()) == set(LAYER_OF), "add new modules to LAYERS (and docs/architecture.md)"


@pytest.mark.parametrize("name", sorted(LAYER_OF))
def test_imports_go_down_only(name):
    tree = modules()[name]
    for target, deferred in internal_imports(name, tree):
        assert target in LAYER_OF, (name, target)
        if deferred:
            assert (name, target) in DEFERRED_ALLOWED, f"{name}: deferred import of {target}"
        if name != "__init__":
            assert LAYER_OF[target] < LAYER_OF[name], f"{name} (layer {LAYER_OF[name]}) imports {target}"


def test_the_part_kind_is_asked_only_where_parts_are_defined():
    for name, tree in modules().items():
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "isinstance":
                kinds = ast.unparse(node.args[1])
                if "Sphere" in kinds or "MeshSurface" in kinds:
                    assert name in ("surfaces", "workcell"), f"{name}: isinstance({kinds})"


def test_scenario_keys_are_read_only_in_the_config_layer():
    for name, tree in modules().items():
        for node in ast.walk(tree):
            if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Attribute):
                if node.value.attr == "data" and ast.unparse(node.value.value) in ("self", "scenario"):
                    assert name in ("config", "scenario"), f"{name}: {ast.unparse(node)}"


def loaded_by(code: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, "-c", f"import sys; {code}; print(' '.join(sorted(sys.modules)))"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return {m.split(".")[0] for m in out.split()}


def test_loading_a_scenario_file_does_not_load_mujoco():
    loaded = loaded_by("from allscan_sim import config; config.parse(config.default_text())")
    assert "mujoco" not in loaded and "numpy" not in loaded


def test_the_cli_loads_only_what_the_default_run_needs():
    loaded = loaded_by("import allscan_sim.cli")
    assert "mujoco" in loaded
    assert not loaded & {
        "trimesh",
        "rerun",
        "embreex",
        "dm_env",
        "tqdm",
        "scipy",
        "ray",
        "matplotlib",
        "optuna",
    }
    assert "pyarrow" not in loaded


def test_the_public_api_is_what_all_lists():
    import allscan_sim

    assert sorted(allscan_sim.__all__) == sorted(allscan_sim._EXPORTS)
    for name in allscan_sim.__all__:
        assert getattr(allscan_sim, name) is not None
