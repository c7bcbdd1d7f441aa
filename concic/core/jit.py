"""Compiled kernels: numba's ``njit`` with a disk cache that a change below the kernel invalidates.

numba's own disk cache (``njit(cache=True)``) stamps a cached function with the
content of its own source file only. A kernel that calls a compiled function
of another module, or reads a constant defined there (numba freezes globals
into the machine code), keeps running the old copy after that other file
changes: numba's documentation lists it under the cache's limitations, and it
happened here with the tyre laws of ``concic.dynamics.tyres``.

``kernel`` compiles like ``njit`` and caches like ``cache=True``, in the same
place (``NUMBA_CACHE_DIR`` when the user set it, else ``__pycache__``), but
stamps each entry with the kernel's file and every file of its package that
the kernel's module imports, directly or through the modules it imports (read
from their import statements, so a constant imported by name is covered as
well as a called kernel). An edit anywhere below a kernel makes it compile
again in the next process; an edit above it (the closed loop, the CLI) does
not. The stamp is computed once per module file and process, from the files'
contents (a few milliseconds).

Arguments reach a cached kernel as values; only what it was compiled against
(its code, its globals, the files named above) is frozen. So a kernel must not
read process-specific values such as a C function's address from a global:
``call_void_pp`` calls a function whose address is passed in as an integer.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.machinery
import os
import re
import sys
from collections.abc import Callable
from typing import Any

import numba
from llvmlite import ir
from numba import types
from numba.core import caching
from numba.extending import intrinsic

# `from a.b import c, d` (also parenthesised over several lines) and `import a.b as c, d`
_FROM_IMPORT = re.compile(rb"^[ \t]*from[ \t]+([.\w]+)[ \t]+import[ \t]+(\([^)]*\)|[^\n#;]*)", re.M)
_IMPORT = re.compile(rb"^[ \t]*import[ \t]+([^\n#;]+)", re.M)

# False under NUMBA_DISABLE_JIT: kernels are then plain Python, and an intrinsic such as
# call_void_pp cannot run at all (the MuJoCo plant steps in Python instead)
JIT_ENABLED = not numba.config.DISABLE_JIT

_file_memo: dict[tuple[str, int, int], tuple[bytes, tuple[str, ...]]] = {}


def _imported_names(source: bytes, module: str, is_package: bool) -> list[str]:
    """Absolute names of the modules ``source`` may import (and of ``from X import n``'s X.n)."""
    names: list[str] = []
    package = module if is_package else module.rpartition(".")[0]
    for base, items in _FROM_IMPORT.findall(source):
        base = base.decode()
        if base.startswith("."):
            dots = len(base) - len(base.lstrip("."))
            anchor = package.split(".")
            anchor = anchor[: len(anchor) - (dots - 1)] if dots > 1 else anchor
            rest = base.lstrip(".")
            base = ".".join([*anchor, rest] if rest else anchor)
        names.append(base)
        for item in items.decode().strip("()").replace("\\", " ").split(","):
            leaf = item.split(" as ")[0].strip()
            if leaf.isidentifier():
                names.append(f"{base}.{leaf}")  # a submodule, if it is one
    for items in _IMPORT.findall(source):
        for item in items.decode().replace("\\", " ").split(","):
            parts = item.split(" as ")[0].strip().split(".")
            # `import a.b.c` binds `a` and reaches c through a's and a.b's attributes
            names.extend(".".join(parts[:i]) for i in range(1, len(parts) + 1) if parts[0])
    return names


def _find_spec(name: str) -> importlib.machinery.ModuleSpec | None:
    """The spec of module ``name`` without importing it (nor, unlike find_spec, its parents)."""
    module = sys.modules.get(name)
    if module is not None:
        return getattr(module, "__spec__", None)
    parent, _, _ = name.rpartition(".")
    path = None
    if parent:
        parent_spec = _find_spec(parent)
        if parent_spec is None or parent_spec.submodule_search_locations is None:
            return None  # the parent is no package: `name` is an attribute, not a module
        path = list(parent_spec.submodule_search_locations)
    for finder in sys.meta_path:
        find = getattr(finder, "find_spec", None)
        spec = find(name, path) if find is not None else None
        if spec is not None:
            return spec
    return None


def _read(path: str, module: str, is_package: bool) -> tuple[bytes, tuple[str, ...]]:
    """(sha256 of the file, the names it imports), memoised on the file's stat."""
    st = os.stat(path)
    key = (path, st.st_mtime_ns, st.st_size)
    found = _file_memo.get(key)
    if found is None:
        with open(path, "rb") as f:
            source = f.read()
        found = (
            hashlib.sha256(source).digest(),
            tuple(_imported_names(source, module, is_package)),
        )
        _file_memo[key] = found
    return found


def dependency_files(module: str) -> dict[str, str]:
    """Module name -> source file of ``module`` and of every module of its top-level package
    that it imports, directly or through the modules it imports."""
    root = module.split(".")[0]
    files: dict[str, str] = {}
    todo = [module]
    seen = set(todo)
    while todo:
        name = todo.pop()
        spec = _find_spec(name)
        origin = getattr(spec, "origin", None)
        if spec is None or not spec.has_location or not origin or not os.path.isfile(origin):
            continue
        files[name] = origin
        is_package = spec.submodule_search_locations is not None
        for other in _read(origin, name, is_package)[1]:
            if (other == root or other.startswith(root + ".")) and other not in seen:
                seen.add(other)
                todo.append(other)
    return files


@functools.cache
def dependency_stamp(module: str) -> str:
    """Hex digest over the contents of ``dependency_files(module)``, in a fixed order; once
    per module and process (every kernel of a module asks for it when it is decorated, and a
    process compiles a kernel against the files as they were when it loaded them)."""
    h = hashlib.sha256()
    for name, path in sorted(dependency_files(module).items()):
        spec = _find_spec(name)
        is_package = spec is not None and spec.submodule_search_locations is not None
        h.update(name.encode() + b"\0" + _read(path, name, is_package)[0])
    return h.hexdigest()


class _StampedLocator(caching._CacheLocator):
    """numba's own locator for the function, with the dependency stamp added to its stamp."""

    def __init__(self, inner: caching._CacheLocator, stamp: str) -> None:
        self._inner = inner
        self._stamp = stamp

    def ensure_cache_path(self) -> None:
        self._inner.ensure_cache_path()

    def get_cache_path(self) -> str:
        return self._inner.get_cache_path()

    def get_source_stamp(self) -> Any:
        return (self._inner.get_source_stamp(), self._stamp)

    def get_disambiguator(self) -> str:
        return self._inner.get_disambiguator()


class _StampedCacheImpl(caching.CompileResultCacheImpl):
    def __init__(self, py_func: Callable) -> None:
        super().__init__(py_func)
        self._locator = _StampedLocator(self._locator, dependency_stamp(py_func.__module__))


class _StampedCache(caching.FunctionCache):
    _impl_class = _StampedCacheImpl


def kernel(fn: Callable | None = None, /, **options: Any) -> Any:
    """``numba.njit(**options)`` cached on disk under the dependency stamp (module docstring).

    Use as ``@kernel`` or ``@kernel(inline="always")``; ``cache`` is not an option here.
    """
    if "cache" in options:
        raise TypeError("kernel() always caches (with its dependency stamp): drop `cache`")

    def wrap(f: Callable) -> Any:
        dispatcher = numba.njit(**options)(f)
        # NUMBA_DISABLE_JIT gives back the Python function: nothing to cache
        if isinstance(getattr(dispatcher, "_cache", None), caching.NullCache):
            dispatcher._cache = _StampedCache(f)
        return dispatcher

    return wrap if fn is None else wrap(fn)


@intrinsic
def call_void_pp(typingctx, address, a, b):
    """Call the C function ``void f(void *, void *)`` at ``address`` with the pointers a, b.

    All three are integers (addresses), so a kernel calling it can be cached: nothing
    process-specific ends up in the machine code.
    """
    if not all(isinstance(t, types.Integer) for t in (address, a, b)):
        return None

    def codegen(context, builder, signature, args):
        void_p = ir.IntType(8).as_pointer()
        fn_type = ir.FunctionType(ir.VoidType(), [void_p, void_p])
        fn = builder.inttoptr(args[0], fn_type.as_pointer())
        builder.call(fn, [builder.inttoptr(args[1], void_p), builder.inttoptr(args[2], void_p)])
        return context.get_dummy_value()

    return types.void(address, a, b), codegen
