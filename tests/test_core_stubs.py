"""The hand-written stubs ``troughscan/_core.pyi`` against the live extension module.

Checked: the module's public classes and functions (and ``__version__``) are exactly those the stub
declares, each class's methods are exactly the stub's, so are its read-only attributes (pyo3 getters,
annotated names in the stub), and the parameter names (their kinds, which have
defaults, and literal defaults) agree wherever the runtime exposes a signature (pyo3's
``__text_signature__``). A runtime parameter named after a Python keyword (``del``) must be spelled
with a trailing underscore in the stub and be positional-only there, since no call can pass it by name.
"""

import ast
import inspect
import keyword
from collections import Counter
from pathlib import Path

import pytest

from troughscan import _core

STUB_PATH = Path(_core.__file__).with_name("_core.pyi")
STUB = ast.parse(STUB_PATH.read_text(encoding="utf-8"), filename=str(STUB_PATH))

P = inspect.Parameter
POSITIONAL = (P.POSITIONAL_ONLY, P.POSITIONAL_OR_KEYWORD)
_NO_DEFAULT = object()  # has no default
_ANY_DEFAULT = object()  # the stub's ``= ...``: a default, value not stated

# Attributes pyo3 / CPython put on every class; not part of the extension's own interface.
_CLASS_BOILERPLATE = {"__new__", "__init__"}


def _is_dunder(name: str) -> bool:
    return name.startswith("__") and name.endswith("__") and len(name) > 4


def _is_public(name: str) -> bool:
    return not name.startswith("_") or _is_dunder(name)


# --- the stub -----------------------------------------------------------------------------------


def _stub_members(body) -> dict[str, ast.AST]:
    """Public names declared in a module or class body: classes, functions, annotated variables."""
    out = {}
    for node in body:
        if isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            name = node.name
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            name = node.target.id
        elif isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            name = node.targets[0].id
        else:
            continue
        if _is_public(name):
            out[name] = node
    return out


def _declared_names(body) -> list[str]:
    names = []
    for node in body:
        if isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            if not any(isinstance(d, ast.Name) and d.id == "overload" for d in node.decorator_list):
                names.append(node.name)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.append(node.target.id)
    return names


STUB_TOP = _stub_members(STUB.body)
STUB_CLASSES = {n: node for n, node in STUB_TOP.items() if isinstance(node, ast.ClassDef)}


def _stub_methods(cls_node: ast.ClassDef) -> dict[str, ast.FunctionDef]:
    return {n: node for n, node in _stub_members(cls_node.body).items() if isinstance(node, ast.FunctionDef)}


def _stub_attributes(cls_node: ast.ClassDef) -> set[str]:
    return {n for n, node in _stub_members(cls_node.body).items() if isinstance(node, (ast.AnnAssign, ast.Assign))}


def _stub_default(node):
    if node is None:
        return _NO_DEFAULT
    if isinstance(node, ast.Constant) and node.value is Ellipsis:
        return _ANY_DEFAULT
    try:
        return ast.literal_eval(node)
    except ValueError:
        return _ANY_DEFAULT


def _stub_params(fn: ast.FunctionDef, *, method: bool) -> list[tuple[str, inspect._ParameterKind, object]]:
    a = fn.args
    positional = [(arg, P.POSITIONAL_ONLY) for arg in a.posonlyargs] + [
        (arg, P.POSITIONAL_OR_KEYWORD) for arg in a.args
    ]
    defaults = [None] * (len(positional) - len(a.defaults)) + list(a.defaults)
    params = [(arg.arg, kind, _stub_default(d)) for (arg, kind), d in zip(positional, defaults)]
    if a.vararg:
        params.append((a.vararg.arg, P.VAR_POSITIONAL, _NO_DEFAULT))
    params += [(arg.arg, P.KEYWORD_ONLY, _stub_default(d)) for arg, d in zip(a.kwonlyargs, a.kw_defaults)]
    if a.kwarg:
        params.append((a.kwarg.arg, P.VAR_KEYWORD, _NO_DEFAULT))
    static = any(isinstance(d, ast.Name) and d.id == "staticmethod" for d in fn.decorator_list)
    if method and not static:
        assert params and params[0][0] in ("self", "cls"), f"{fn.name}: first parameter should be self"
        params = params[1:]
    return params


# --- the runtime --------------------------------------------------------------------------------


def _runtime_top() -> dict[str, object]:
    # (pyo3 lists every added function in ``__all__``, private ones such as ``_panic_check`` too)
    listed = {n for n in getattr(_core, "__all__", ()) if _is_public(n)}
    names = {n for n in dir(_core) if not n.startswith("_")} | listed
    if hasattr(_core, "__version__"):
        names.add("__version__")
    return {n: getattr(_core, n) for n in names}


def _runtime_methods(cls: type) -> dict[str, object]:
    """Methods the class itself defines: public ones and special methods (``__len__``…)."""
    return {n: v for n, v in vars(cls).items() if callable(v) and _is_public(n) and n not in _CLASS_BOILERPLATE}


def _runtime_attributes(cls: type) -> set[str]:
    """Attributes the class itself defines as data descriptors (pyo3 getters)."""
    return {n for n, v in vars(cls).items() if _is_public(n) and not _is_dunder(n) and inspect.isdatadescriptor(v)}


def _params_from_text(text: str) -> list[tuple[str, inspect._ParameterKind, object]]:
    """Parse a pyo3 ``__text_signature__`` that ``inspect`` refuses (e.g. a parameter named ``del``)."""
    inner = text.strip()
    assert inner.startswith("(") and inner.endswith(")"), text
    parts = [p.strip() for p in inner[1:-1].split(",") if p.strip()]
    kind = P.POSITIONAL_OR_KEYWORD
    if "/" in parts:
        kind = P.POSITIONAL_ONLY
    out = []
    for part in parts:
        if part == "/":
            kind = P.POSITIONAL_OR_KEYWORD
            continue
        if part == "*":
            kind = P.KEYWORD_ONLY
            continue
        if part.startswith("$"):  # $self, $type, $module: the bound argument
            continue
        name, eq, default = part.partition("=")
        name, value = name.strip(), _NO_DEFAULT
        if eq:
            try:
                value = ast.literal_eval(default.strip())
            except ValueError:
                value = _ANY_DEFAULT
        if name.startswith("**"):
            out.append((name[2:], P.VAR_KEYWORD, _NO_DEFAULT))
        elif name.startswith("*"):
            out.append((name[1:], P.VAR_POSITIONAL, _NO_DEFAULT))
            kind = P.KEYWORD_ONLY
        else:
            out.append((name, kind, value))
    return out


def _runtime_params(obj, *, method: bool):
    """Parameters from the runtime signature, without ``self``; None when there is no signature."""
    try:
        sig = inspect.signature(obj)
    except (ValueError, TypeError):
        text = getattr(obj, "__text_signature__", None)
        return None if text is None else _params_from_text(text)
    params = [(p.name, p.kind, _NO_DEFAULT if p.default is P.empty else p.default) for p in sig.parameters.values()]
    if method and params and params[0][0] == "self":
        params = params[1:]
    return params


RUNTIME_TOP = _runtime_top()
RUNTIME_CLASSES = {n: v for n, v in RUNTIME_TOP.items() if isinstance(v, type)}


def _signature_cases():
    cases = []
    for name, obj in sorted(RUNTIME_TOP.items()):
        node = STUB_TOP.get(name)
        if isinstance(obj, type) and isinstance(node, ast.ClassDef):
            methods = _stub_methods(node)
            init = methods.get("__init__") or methods.get("__new__")
            if init is not None:
                cases.append(pytest.param(obj, init, True, id=f"{name}.{init.name}"))
            for mname, mobj in sorted(_runtime_methods(obj).items()):
                if mname in methods:
                    cases.append(pytest.param(mobj, methods[mname], True, id=f"{name}.{mname}"))
        elif callable(obj) and isinstance(node, ast.FunctionDef):
            cases.append(pytest.param(obj, node, False, id=name))
    return cases


# --- tests --------------------------------------------------------------------------------------


def test_stub_has_no_duplicate_declarations():
    dups = {n for n, k in Counter(_declared_names(STUB.body)).items() if k > 1}
    for node in STUB_CLASSES.values():
        dups |= {f"{node.name}.{n}" for n, k in Counter(_declared_names(node.body)).items() if k > 1}
    assert not dups, f"declared more than once in {STUB_PATH.name}: {sorted(dups)}"


def test_module_members_match():
    runtime, stub = set(RUNTIME_TOP), set(STUB_TOP)
    assert not runtime - stub, (
        f"exposed by troughscan._core but missing from {STUB_PATH.name}: {sorted(runtime - stub)}"
    )
    assert not stub - runtime, (
        f"declared in {STUB_PATH.name} but absent from troughscan._core: {sorted(stub - runtime)}"
    )


def test_member_kinds_match():
    for name, node in STUB_TOP.items():
        obj = RUNTIME_TOP.get(name)
        if obj is None:
            continue
        if isinstance(node, ast.ClassDef):
            assert isinstance(obj, type), f"{name} is a class in the stub, {type(obj).__name__} at runtime"
        elif isinstance(node, ast.FunctionDef):
            assert callable(obj) and not isinstance(obj, type), (
                f"{name} is a function in the stub, {type(obj).__name__} at runtime"
            )
        else:
            assert not callable(obj), f"{name} is a variable in the stub, {type(obj).__name__} at runtime"
            ann = getattr(node, "annotation", None)
            if isinstance(ann, ast.Name) and ann.id in ("str", "int", "float", "bool"):
                assert type(obj).__name__ == ann.id, f"{name}: stub says {ann.id}, runtime is {type(obj).__name__}"


@pytest.mark.parametrize("name", sorted(RUNTIME_CLASSES))
def test_class_methods_match(name):
    node = STUB_CLASSES.get(name)
    if node is None:
        pytest.fail(f"class {name} missing from {STUB_PATH.name}")
    runtime = set(_runtime_methods(RUNTIME_CLASSES[name]))
    stub = set(_stub_methods(node)) - _CLASS_BOILERPLATE
    assert not runtime - stub, f"{name}: methods missing from the stub: {sorted(runtime - stub)}"
    assert not stub - runtime, f"{name}: stub methods absent at runtime: {sorted(stub - runtime)}"


@pytest.mark.parametrize("name", sorted(RUNTIME_CLASSES))
def test_class_attributes_match(name):
    node = STUB_CLASSES.get(name)
    if node is None:
        pytest.fail(f"class {name} missing from {STUB_PATH.name}")
    runtime, stub = _runtime_attributes(RUNTIME_CLASSES[name]), _stub_attributes(node)
    assert not runtime - stub, f"{name}: attributes missing from the stub: {sorted(runtime - stub)}"
    assert not stub - runtime, f"{name}: stub attributes absent at runtime: {sorted(stub - runtime)}"


def test_constructors_declared():
    for name, node in STUB_CLASSES.items():
        methods = _stub_methods(node)
        assert "__init__" in methods or "__new__" in methods, f"{name}: no constructor in the stub"


@pytest.mark.parametrize("obj, node, method", _signature_cases())
def test_signature_matches(obj, node, method):
    runtime = _runtime_params(obj, method=method)
    if runtime is None:
        pytest.skip("no runtime signature")
    stub = _stub_params(node, method=method)

    expected = [n + "_" if keyword.iskeyword(n) else n for n, _, _ in runtime]
    assert [n for n, _, _ in stub] == expected, "parameter names differ"

    for (rname, rkind, rdef), (sname, skind, sdef) in zip(runtime, stub):
        if keyword.iskeyword(rname):
            assert skind == P.POSITIONAL_ONLY, f"{sname}: stands for keyword {rname!r}, must be positional-only"
        elif rkind in POSITIONAL:
            # Narrowing to positional-only is allowed (needed before a renamed keyword parameter).
            assert skind in POSITIONAL, f"{sname}: {skind.description} in the stub, {rkind.description} at runtime"
            if rkind == P.POSITIONAL_ONLY:
                assert skind == P.POSITIONAL_ONLY, f"{sname}: positional-only at runtime"
        else:
            assert skind == rkind, f"{sname}: {skind.description} in the stub, {rkind.description} at runtime"
        assert (sdef is _NO_DEFAULT) == (rdef is _NO_DEFAULT), (
            f"{sname}: {'no default' if sdef is _NO_DEFAULT else 'a default'} in the stub, "
            f"{'none' if rdef is _NO_DEFAULT else repr(rdef)} at runtime"
        )
        if _ANY_DEFAULT not in (sdef, rdef) and _NO_DEFAULT not in (sdef, rdef):
            assert sdef == rdef, f"{sname}: default {sdef!r} in the stub, {rdef!r} at runtime"


def test_a_rust_panic_reaches_python_as_internal_error_not_panic_exception():
    # The last line of every binding (errors::guard): a panic, on the calling thread or in a
    # rayon worker, is troughscan's InternalError (an Exception), not pyo3's PanicException
    # (a BaseException that `except Exception` would not catch).
    from troughscan.errors import InternalError, TroughscanError

    for in_worker in (False, True):
        with pytest.raises(InternalError, match=r"_panic_check: internal error \(boom\)") as info:
            _core._panic_check("boom", in_worker)
        assert isinstance(info.value, TroughscanError) and isinstance(info.value, Exception)
