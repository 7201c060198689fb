"""Docstrings: the examples run, and every public name is documented in numpydoc form.

Two families of checks, independent of ``[tool.pytest.ini_options]``:

* every docstring example (``>>>``) of every public fjctl module runs with
  :mod:`doctest`, exactly as ``python -m pytest --doctest-modules fjctl``
  would run it;
* every name in a public module's ``__all__`` has a docstring that numpydoc
  parses, with a ``Parameters`` section documenting each argument of a
  function (or of a class constructor, where ``Attributes`` also counts),
  and a ``Returns`` (or ``Yields``) section for a function that returns a
  value; constants carry a ``#:`` documentation comment.

Public modules are found by walking the package: every module whose dotted
name has no component starting with ``_`` (the generated arm modules and the
code-generation templates are not API).
"""

from __future__ import annotations

import ast
import dataclasses
import doctest
import importlib
import importlib.util
import inspect
import pkgutil
import textwrap
import types
import warnings
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

# numpydoc is part of the test extra: a missing numpydoc is an installation
# error, not a reason to skip the docstring checks silently.
from numpydoc.docscrape import NumpyDocString

import fjctl

#: Names whose docstrings are known not to satisfy the checks yet, with the
#: reason; each is marked xfail (strict, so a fix shows up as XPASS).
#: Empty when every public docstring is complete.
KNOWN_FAILURES: dict[str, str] = {}
#: Known failures that may be fixed at any time without failing the suite
#: (xfail without ``strict``); empty when every such docstring is complete.
NOT_STRICT: set[str] = set()

#: Packages that are not API even without a leading underscore.
EXCLUDED_PACKAGES = ("fjctl.symbolic.templates",)


def _public_module_names() -> list[str]:
    names = ["fjctl"]
    for info in pkgutil.walk_packages(fjctl.__path__, prefix="fjctl."):
        parts = info.name.split(".")
        if any(p.startswith("_") for p in parts):
            continue
        if info.name.startswith(EXCLUDED_PACKAGES) or info.name == "fjctl.__main__":
            continue
        names.append(info.name)
    return sorted(names)


PUBLIC_MODULES = _public_module_names()


def _import(name: str) -> types.ModuleType:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return importlib.import_module(name)


def _public_objects() -> Iterator[tuple[str, str, Any]]:
    """``(module, name, object)`` for every entry of every public ``__all__``."""
    for modname in PUBLIC_MODULES:
        module = _import(modname)
        for name in getattr(module, "__all__", ()):
            yield modname, name, getattr(module, name)


def _param(modname: str, name: str) -> Any:
    qualified = f"{modname}.{name}"
    marks = []
    if qualified in KNOWN_FAILURES:
        strict = qualified not in NOT_STRICT
        marks.append(pytest.mark.xfail(reason=KNOWN_FAILURES[qualified], strict=strict))
    return pytest.param(modname, name, id=qualified, marks=marks)


PUBLIC_NAMES = [_param(m, n) for m, n, _ in _public_objects()]


# -- doctests ------------------------------------------------------------------------


def _modules_with_examples() -> list[str]:
    finder = doctest.DocTestFinder(exclude_empty=True)
    out = []
    for modname in PUBLIC_MODULES:
        tests = finder.find(_import(modname), modname)
        if any(t.examples for t in tests):
            out.append(modname)
    return out


@pytest.mark.parametrize("modname", _modules_with_examples())
def test_docstring_examples_run(modname: str) -> None:
    module = _import(modname)
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    with np.printoptions(legacy=False):
        result = doctest.testmod(module, optionflags=flags, report=False, verbose=False)
    assert result.attempted > 0
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed"


def test_public_modules_found() -> None:
    # The walk must see the modules the documentation promises.
    for name in (
        "fjctl.models", "fjctl.robot", "fjctl.symbolic", "fjctl.plant", "fjctl.reference",
        "fjctl.saturation", "fjctl.rbf", "fjctl.smc", "fjctl.gains", "fjctl.ekf",
        "fjctl.baselines", "fjctl.signals", "fjctl.closedloop", "fjctl.fused",
        "fjctl.blocks", "fjctl.metrics", "fjctl.derive",
    ):
        assert name in PUBLIC_MODULES


@pytest.mark.parametrize("modname", PUBLIC_MODULES)
def test_module_has_docstring_and_all(modname: str) -> None:
    module = _import(modname)
    assert inspect.getdoc(module), f"{modname} has no module docstring"
    assert hasattr(module, "__all__"), f"{modname} defines no __all__"
    missing = [n for n in module.__all__ if not hasattr(module, n)]
    assert not missing, f"{modname}.__all__ lists undefined names {missing}"


# -- numpydoc structure --------------------------------------------------------------


def _returns_value(fn: Any) -> bool:
    """Whether a function has a ``return <value>`` (ignoring nested functions)."""
    try:
        source = textwrap.dedent(inspect.getsource(fn))
    except (OSError, TypeError):
        annotation = inspect.signature(fn).return_annotation
        return annotation not in (None, "None", inspect.Signature.empty)
    tree = ast.parse(source)
    node = tree.body[0]
    assert isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))

    def walk(body: list[ast.stmt]) -> bool:
        for stmt in body:
            for sub in _own_nodes(stmt):
                if isinstance(sub, ast.Return) and sub.value is not None:
                    if not (isinstance(sub.value, ast.Constant) and sub.value.value is None):
                        return True
        return False

    return walk(node.body)


def _own_nodes(node: ast.AST) -> Iterator[ast.AST]:
    """``ast.walk`` that does not descend into nested functions, lambdas or classes."""
    yield node
    for child in ast.iter_child_nodes(node):
        if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
            continue
        yield from _own_nodes(child)


def _is_generator(fn: Any) -> bool:
    return inspect.isgeneratorfunction(fn)


def _documented(doc: Any, *sections: str) -> set[str]:
    names: set[str] = set()
    for section in sections:
        for entry in doc[section]:
            for part in entry.name.split(","):
                names.add(part.strip().lstrip("*"))
    return names


def _signature_names(fn: Any, skip_first: bool = False) -> list[str]:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return []
    params = list(sig.parameters.values())
    if skip_first and params:
        params = params[1:]
    return [p.name for p in params]


def _parse(obj: Any, qualified: str) -> Any:
    text = inspect.getdoc(obj)
    assert text, f"{qualified} has no docstring"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpydoc warns on unknown sections
        try:
            return NumpyDocString(text)
        except Exception as exc:  # numpydoc raises ValueError or warns
            pytest.fail(f"{qualified}: docstring is not valid numpydoc: {exc}")


def _check_function(fn: Any, qualified: str) -> list[str]:
    doc = _parse(fn, qualified)
    problems = []
    names = _signature_names(fn)
    if names:
        if not doc["Parameters"]:
            problems.append("takes arguments but has no Parameters section")
        else:
            documented = _documented(doc, "Parameters", "Other Parameters")
            missing = [n for n in names if n not in documented]
            if missing:
                problems.append(f"arguments not in Parameters: {', '.join(missing)}")
    if _is_generator(fn):
        if not doc["Yields"]:
            problems.append("is a generator but has no Yields section")
    elif _returns_value(fn) and not doc["Returns"]:
        problems.append("returns a value but has no Returns section")
    return problems


def _constructor_names(cls: type) -> list[str]:
    if dataclasses.is_dataclass(cls):
        return [f.name for f in dataclasses.fields(cls) if f.init]
    init = cls.__dict__.get("__init__")
    if init is None:
        # Inherited constructor: documented where it is defined.
        return []
    return _signature_names(init, skip_first=True)


def _check_class(cls: type, qualified: str) -> list[str]:
    doc = _parse(cls, qualified)
    if issubclass(cls, BaseException) and "__init__" not in cls.__dict__:
        return []  # an exception with the inherited constructor: a summary suffices
    problems = []
    if not (doc["Parameters"] or doc["Attributes"]):
        problems.append("has neither a Parameters nor an Attributes section")
    names = [n for n in _constructor_names(cls) if n not in ("args", "kwargs")]
    documented = _documented(doc, "Parameters", "Other Parameters", "Attributes")
    missing = [n for n in names if n not in documented]
    if missing:
        problems.append(f"constructor arguments not documented: {', '.join(missing)}")
    return problems


def _documented_assignments(source: str) -> set[str]:
    """Module-level names assigned right after a ``#:`` comment or followed by a string.

    Sphinx's rule for documenting data, which autodoc renders.
    """
    lines = source.splitlines()
    tree = ast.parse(source)
    names: set[str] = set()
    body = tree.body
    for k, node in enumerate(body):
        if isinstance(node, ast.Assign):
            targets = [t.id for t in node.targets if isinstance(t, ast.Name)]
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            targets = [node.target.id]
        else:
            continue
        comment = node.lineno >= 2 and lines[node.lineno - 2].lstrip().startswith("#:")
        nxt = body[k + 1] if k + 1 < len(body) else None
        docstring = (
            isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        )
        if comment or docstring:
            names.update(targets)
    return names


def _attribute_docs() -> set[str]:
    """Names documented as data (``#:`` comments) anywhere in fjctl."""
    names: set[str] = set()
    for info in pkgutil.walk_packages(fjctl.__path__, prefix="fjctl."):
        if info.name.startswith(("fjctl._generated", *EXCLUDED_PACKAGES)):
            continue
        spec = importlib.util.find_spec(info.name)
        if spec is not None and spec.origin and spec.origin.endswith(".py"):
            with open(spec.origin, encoding="utf-8") as handle:
                names |= _documented_assignments(handle.read())
    return names


_ATTRIBUTE_DOCS = _attribute_docs()


@pytest.mark.parametrize(("modname", "name"), PUBLIC_NAMES)
def test_public_name_is_documented(modname: str, name: str) -> None:
    module = _import(modname)
    obj = getattr(module, name)
    qualified = f"{modname}.{name}"
    if isinstance(obj, types.ModuleType):
        assert inspect.getdoc(obj), f"{qualified}: module without a docstring"
        return
    if inspect.isclass(obj):
        problems = _check_class(obj, qualified)
    elif inspect.isfunction(obj) or inspect.isbuiltin(obj):
        problems = _check_function(obj, qualified)
    else:
        if name.startswith("__") and name.endswith("__"):
            return  # __version__ and friends
        problems = [] if name in _ATTRIBUTE_DOCS else ["constant without a #: comment"]
    assert not problems, f"{qualified}: " + "; ".join(problems)
