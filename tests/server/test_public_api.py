"""server/ stays on SQLAlchemy's, FastAPI's and Starlette's public APIs, so that a release of
theirs cannot break the move silently (issue 27; requirements.lock pins them meanwhile).

Read from the source: no import of an underscore name or module of theirs, no use of a private
attribute that they define and server/ does not, and no override of ``get_route_handler``.
"""

from __future__ import annotations

import ast
import importlib.util
import re
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LIBRARIES = ("sqlalchemy", "fastapi", "starlette")


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _trees(folder: Path) -> dict[Path, ast.Module]:
    return {path: ast.parse(path.read_text(), str(path)) for path in sorted(folder.rglob("*.py"))}


def private_imports(folder: Path) -> list[str]:
    """``file:line name`` of each import of a library's underscore name or module."""
    found = []
    for path, tree in _trees(folder).items():
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                modules, names = [node.module], [alias.name for alias in node.names]
            elif isinstance(node, ast.Import):
                modules, names = [alias.name for alias in node.names], []
            else:
                continue
            for module in modules:
                if module.split(".")[0] not in LIBRARIES:
                    continue
                for name in [*module.split(".")[1:], *names]:
                    if _private(name):
                        found.append(f"{path.relative_to(folder.parent)}:{node.lineno} {name}")
    return found


@cache
def _library_source() -> str:
    texts = []
    for library in LIBRARIES:
        folder = Path(importlib.util.find_spec(library).origin).parent
        texts += [path.read_text(errors="replace") for path in folder.rglob("*.py")]
    return "\n".join(texts)


#: Underscore names that SQLAlchemy documents as public (``Row``'s, named so as not to clash
#: with columns).
PUBLIC = {"_mapping", "_fields", "_asdict", "_t", "_tuple"}


def _own_names(trees) -> set[str]:
    """The underscore names server/ gives its own objects: methods and class attributes, stored
    attributes, ``__slots__`` and ``setattr`` names."""
    own: set[str] = set()
    for tree in trees.values():
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef):
                for item in node.body:
                    if isinstance(item, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                        own.add(item.name)
                    targets = getattr(item, "targets", None) or [getattr(item, "target", None)]
                    own.update(t.id for t in targets if isinstance(t, ast.Name))
                    if isinstance(item, ast.Assign) and any(
                        isinstance(t, ast.Name) and t.id == "__slots__" for t in item.targets
                    ):
                        own.update(
                            c.value for c in ast.walk(item.value) if isinstance(c, ast.Constant)
                        )
            elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
                own.add(node.attr)
            elif (
                isinstance(node, ast.Call)
                and ast.unparse(node.func) in ("setattr", "object.__setattr__")
                and len(node.args) > 1
                and isinstance(node.args[1], ast.Constant)
            ):
                own.add(node.args[1].value)
    return own


def _attributes(tree) -> list[tuple[int, str]]:
    """(line, name) of each ``x.name`` and ``getattr(x, "name")``."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            yield node.lineno, node.attr
        elif (
            isinstance(node, ast.Call)
            and ast.unparse(node.func) in ("getattr", "hasattr")
            and len(node.args) > 1
            and isinstance(node.args[1], ast.Constant)
        ):
            yield node.lineno, node.args[1].value


def private_attributes(folder: Path) -> list[str]:
    """``file:line name`` of each use of an underscore attribute that server/ does not give its
    own objects and the libraries define."""
    trees = _trees(folder)
    own = _own_names(trees) | PUBLIC
    found = []
    for path, tree in trees.items():
        for line, name in sorted(set(_attributes(tree))):
            if _private(name) and name not in own:
                defined = rf"(def|class)\s+{name}\b|\.{name}\s*[:=]|^\s*{name}\s*[:=]"
                if re.search(defined, _library_source(), re.MULTILINE):
                    found.append(f"{path.relative_to(folder.parent)}:{line} {name}")
    return found


def route_handler_overrides(folder: Path) -> list[str]:
    return [
        f"{path.relative_to(folder.parent)}:{node.lineno}"
        for path, tree in _trees(folder).items()
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
        and node.name == "get_route_handler"
    ]


def test_the_checks_find_what_they_look_for(tmp_path):
    package = tmp_path / "server"
    package.mkdir()
    (package / "bad.py").write_text(
        "from sqlalchemy.sql._typing import Thing\n"
        "from fastapi.routing import _merge_lifespan_context, APIRoute\n"
        "import starlette._utils\n"
        "class Route(APIRoute):\n"
        "    def get_route_handler(self):\n"
        "        self._mine = 1\n"
        "        return self._mine, compiled._bind_processors, kind._cached_result_processor\n"
        "def _returning(): return getattr(statement, '_returning'), row._mapping\n"
    )
    assert private_imports(package) == [
        "server/bad.py:1 _typing",
        "server/bad.py:2 _merge_lifespan_context",
        "server/bad.py:3 _utils",
    ]
    assert private_attributes(package) == [
        "server/bad.py:7 _bind_processors",
        "server/bad.py:7 _cached_result_processor",
        "server/bad.py:8 _returning",
    ]
    assert route_handler_overrides(package) == ["server/bad.py:5"]


def test_server_imports_no_private_name_of_sqlalchemy_or_fastapi():
    assert private_imports(ROOT / "server") == []


def test_server_uses_no_private_attribute_of_sqlalchemy_or_fastapi():
    """server/play/store.py compiles its statements with ``compile()`` and converts values by
    its own table, not through SQLAlchemy's internals."""
    assert private_attributes(ROOT / "server") == []


def test_no_route_class_overrides_get_route_handler():
    """The participant's routes are plain FastAPI routes (server/play/routes.py)."""
    assert route_handler_overrides(ROOT / "server") == []
