"""The package's house rules (DESIGN.md, "where they live"), checked on the source tree."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "vreelab"

# Algorithm groups: pure functions and small classes over arrays.
ALGORITHMS = ("camera", "calibration", "optical", "hand", "inertial", "fusion")
# What they must never import: the runtime and the outside world.
RUNTIME = ("sources", "net", "live", "cli", "experiments")
HEAVY = ("cv2", "numba", "scipy", "skimage", "filterpy", "socket")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported_modules(path: Path, name: str | None = None):
    """Absolute names of the modules a source file imports (relative imports resolved)."""
    name = name or _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module
            yield target, node.lineno
            for alias in node.names:  # `from .. import sources` imports a module too
                yield f"{target}.{alias.name}", node.lineno


def _sources():
    return sorted(PACKAGE.rglob("*.py"))


def test_importing_vreelab_loads_no_heavy_module():
    code = ("import sys, json, vreelab; "
            "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))")
    loaded = json.loads(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                                       text=True, cwd=ROOT).stdout)
    assert not set(HEAVY) & set(loaded), set(HEAVY) & set(loaded)


def test_the_lazy_names_resolve_to_the_objects_of_their_packages():
    import vreelab

    for name in vreelab.__all__:
        assert getattr(vreelab, name) is not None, name
    from vreelab.camera import Camera
    from vreelab.optical import AsyncTracker

    assert vreelab.Camera is Camera and vreelab.AsyncTracker is AsyncTracker
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        vreelab.not_a_name  # noqa: B018


def test_algorithm_groups_never_import_the_runtime():
    offending = []
    for path in _sources():
        name = _module_name(path)
        group = name.split(".")[1] if name.count(".") else ""
        if group not in ALGORITHMS:
            continue
        for target, line in _imported_modules(path):
            parts = target.split(".")
            if parts[0] == "vreelab" and len(parts) > 1 and parts[1] in RUNTIME:
                offending.append(f"{path.relative_to(ROOT)}:{line} imports {target}")
    assert not offending, "\n".join(offending)


# The outside world an algorithm never touches (DESIGN: no sockets, cameras, threads, clocks,
# printing or file reading). Allowed: the camera file's module.
OUTSIDE = ("socket", "selectors", "threading", "multiprocessing", "subprocess", "time")
OUTSIDE_CALLS = ("print", "open", "input")
ALLOWED = {"vreelab/camera/files.py": {"read_text", "write_text", "write_bytes"}}


def _outside_uses(path: Path, allowed=frozenset()):
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import | ast.ImportFrom):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            for name in names:
                if name.split(".")[0] in OUTSIDE and name.split(".")[0] not in allowed:
                    yield f"{node.lineno}: imports {name}"
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
            if (name in OUTSIDE_CALLS or name in ("read_text", "write_text", "read_bytes", "write_bytes")) \
                    and name not in allowed:
                yield f"{node.lineno}: calls {name}()"


def test_algorithm_groups_do_no_input_output_threads_or_clocks():
    offending = []
    for path in _sources():
        name = _module_name(path)
        if (name.split(".")[1] if name.count(".") else "") not in ALGORITHMS:
            continue
        where = str(path.relative_to(ROOT))
        offending += [f"{where}:{use}" for use in _outside_uses(path, ALLOWED.get(where, frozenset()))]
    assert not offending, "\n".join(offending)


def test_the_outside_world_check_sees_a_socket_and_a_print(tmp_path):
    fake = tmp_path / "probe.py"
    fake.write_text("import socket\nfrom time import sleep\nprint('x')\nopen('f')\n")
    assert len(list(_outside_uses(fake))) == 4


def test_the_import_walk_sees_a_forbidden_import(tmp_path):
    # the check above must be able to fail: a relative import of the runtime is found
    fake = tmp_path / "probe.py"
    fake.write_text("from ..net import Receiver\nfrom .. import cli\nimport vreelab.live\n")
    targets = [t for t, _ in _imported_modules(fake, "vreelab.optical.probe")]
    assert {"vreelab.net", "vreelab.cli", "vreelab.live"} <= set(targets)


def _notebook_cells(path: Path):
    for i, cell in enumerate(json.loads(path.read_text())["cells"]):
        if cell["cell_type"] == "code":
            source = "".join(cell["source"])
            # IPython magics are not Python
            lines = [line for line in source.splitlines() if not line.lstrip().startswith(("%", "!"))]
            source = "\n".join(lines)
            yield i, ast.parse(source, f"{path.name} cell {i}")


def _python_trees():
    for folder in ("vreelab", "tests", "evaluation"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            yield path.relative_to(ROOT), ast.parse(path.read_text(), str(path))
    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        for i, tree in _notebook_cells(path):
            yield f"{path.relative_to(ROOT)} cell {i}", tree
    yield "conftest.py", ast.parse((ROOT / "conftest.py").read_text())


def test_nothing_manipulates_the_module_search_path():
    offending = [
        f"{where}:{node.lineno}"
        for where, tree in _python_trees()
        for node in ast.walk(tree)
        if isinstance(node, ast.Attribute) and node.attr == "path"
        and isinstance(node.value, ast.Name) and node.value.id == "sys"
    ]
    assert not offending, offending


def test_notebook_cells_define_no_function_or_class_and_run_no_loop():
    offending = []
    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        for i, tree in _notebook_cells(path):
            for node in ast.walk(tree):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef | ast.Lambda
                              | ast.For | ast.While):
                    offending.append(f"{path.name} cell {i} line {node.lineno}: {type(node).__name__}")
    assert not offending, "\n".join(offending)


def test_every_package_says_what_it_holds():
    for init in sorted(PACKAGE.rglob("__init__.py")):
        doc = ast.get_docstring(ast.parse(init.read_text()))
        assert doc and len(doc.split()) >= 8, f"{init.relative_to(ROOT)}: no docstring"
