"""Compiled kernels: built ahead of time where the install could, else numba's ``njit``,
with a disk cache that a change below the kernel invalidates.

Two ways a ``@kernel`` function runs compiled:

* **Ahead of time.** Installing concic builds every kernel declared with an
  argument signature (``@kernel(aot="f8[:, ::1], b1, f8")``, numba's type
  syntax) into the extension module ``concic._kernels_aot`` with numba's pycc
  (``concic.core.aot_build``), next to a stamp of each kernel module's sources.
  A process whose kernel modules match their stamps calls that machine code and
  never imports numba: importing numba and setting up its compiler (~0.5 s) was
  most of a short run's fixed cost. The compiled functions do not check their
  arguments (a float32 array would be read as float64 bytes), so each call is
  checked against the declared signature first (dtype, dimensions, contiguity,
  integer scalars), and a call that does not match goes to the JIT below: it is
  slower, never wrong. A hot caller checks its fixed arguments once with
  ``trusted``.
* **Just in time.** Everything else (a kernel without a signature called from
  Python, a module edited since the build, no build at all, ``CONCIC_JIT=1``)
  compiles with numba on first use and is cached on disk.

numba's own disk cache (njit with ``cache=True``) stamps a cached function with the
content of its own source file only. A kernel that calls a compiled function
of another module, or reads a constant defined there (numba freezes globals
into the machine code), keeps running the old copy after that other file
changes: numba's documentation lists it under the cache's limitations, and it
happened here with the tyre laws of ``concic.dynamics.tyres``. Both the
ahead-of-time stamp and the JIT cache (``concic.core.jit_numba``) therefore use
``dependency_stamp``: the kernel's file and every file of its package that the
kernel's module imports, directly or through the modules it imports (read from
their import statements, so a constant imported by name is covered as well as
a called kernel). An edit anywhere below a kernel makes it compile again in the
next process; an edit above it (the closed loop, the CLI) does not. The stamp
is computed once per module file and process, from the files' contents (a few
milliseconds).

Arguments reach a compiled kernel as values; only what it was compiled against
(its code, its globals, the files named above) is frozen. So a kernel must not
read process-specific values such as a C function's address from a global:
``call_void_pp`` calls a function whose address is passed in as an integer.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.machinery
import os
import re
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

AOT_MODULE = "concic._kernels_aot"


def _env_flag(name: str) -> bool:
    try:
        return int(os.environ.get(name, "0") or "0") != 0
    except ValueError:  # numba, too, ignores a value it cannot read
        return False


# False under NUMBA_DISABLE_JIT: kernels are then plain Python, and an intrinsic such as
# call_void_pp cannot run at all (the MuJoCo plant steps in Python instead)
JIT_ENABLED = not _env_flag("NUMBA_DISABLE_JIT")

# `from a.b import c, d` (also parenthesised over several lines) and `import a.b as c, d`
_FROM_IMPORT = re.compile(rb"^[ \t]*from[ \t]+([.\w]+)[ \t]+import[ \t]+(\([^)]*\)|[^\n#;]*)", re.M)
_IMPORT = re.compile(rb"^[ \t]*import[ \t]+([^\n#;]+)", re.M)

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


def stamp_number(module: str) -> int:
    """``dependency_stamp(module)`` as the positive int64 an ahead-of-time build records."""
    return int(dependency_stamp(module)[:15], 16)


def export_name(module: str, name: str) -> str:
    """The name of kernel ``module.name`` in the ahead-of-time module (``stamp`` for the
    module's stamp)."""
    return f"{module.replace('.', '_')}__{name}"


@functools.cache
def _aot_exports(module: str) -> dict[str, Callable] | None:
    """Kernel name -> prebuilt function of ``module``, or None where the ahead-of-time build
    is missing, disabled, or built from other sources than the module's current ones."""
    if _env_flag("CONCIC_JIT") or not JIT_ENABLED:
        return None
    try:
        aot = importlib.import_module(AOT_MODULE)
    except ImportError:
        return None
    stamp = getattr(aot, export_name(module, "stamp"), None)
    if stamp is None or stamp() != stamp_number(module):
        return None
    prefix = export_name(module, "")
    return {name[len(prefix) :]: getattr(aot, name) for name in dir(aot) if name.startswith(prefix)}


def prebuilt(module: str) -> bool:
    """Whether ``module``'s kernels run from a fresh ahead-of-time build in this process."""
    return _aot_exports(module) is not None


_DTYPES = {"f8": "float64", "f4": "float32", "i8": "int64", "i4": "int32", "u1": "uint8"}
_ARG = re.compile(r"^(?P<dtype>[a-z]\d)(?:\[(?P<dims>[^\]]*)\])?$")


def split_signature(signature: str) -> list[str]:
    """The arguments of ``"f8[:, ::1], b1, f8"``: commas inside brackets do not split."""
    args, depth, current = [], 0, ""
    for ch in signature:
        depth += (ch == "[") - (ch == "]")
        if ch == "," and depth == 0:
            args.append(current.strip())
            current = ""
        else:
            current += ch
    if current.strip():
        args.append(current.strip())
    return args


def parse_argument(arg: str) -> tuple[str, bool]:
    """(numba's type text, read-only) of one signature argument: ``const`` before an array
    marks one the kernel only reads (the build compiles it read-only, so a write to it is a
    compile error, and the check then accepts a read-only array there)."""
    text = arg.strip()
    const = text.startswith("const ")
    return (text[len("const ") :].strip() if const else text), const


def _condition(i: int, arg: str, env: dict[str, Any]) -> str:
    """Python test that argument ``a<i>`` matches ``arg`` (unboxable by the prebuilt code)."""
    text, const = parse_argument(arg)
    match = _ARG.match(text.replace(" ", ""))
    code = match and match["dtype"]
    if code is None or (code not in _DTYPES and code != "b1"):
        raise ValueError(f"kernel signature argument {arg!r}: use f8, f4, i8, i4, u1, b1 or arrays")
    a = f"a{i}"
    if match["dims"] is None:
        if const:
            raise ValueError(f"kernel signature argument {arg!r}: only arrays can be const")
        # the prebuilt code converts scalars with the number protocol: only numbers get there
        # (a string or None goes to the JIT, which refuses it by name), and an integer
        # argument must be an integer (a float would be truncated where the JIT would
        # compile a float version)
        return f"isinstance({a}, _integral)" if code[0] in "iu" else f"isinstance({a}, _real)"
    dims = match["dims"].split(",")
    if not all(d in (":", "::1") for d in dims) or "::1" in dims[:-1] or code == "b1":
        raise ValueError(f"kernel signature argument {arg!r}: dimensions are ':' or a last '::1'")
    env[f"d{i}"] = np.dtype(_DTYPES[code])
    dtype = f"({a}.dtype is d{i} or {a}.dtype == d{i})"  # `is` first: builtin dtypes are shared
    test = f"type({a}) is _ndarray and {dtype} and {a}.ndim == {len(dims)}"
    if dims[-1] == "::1":
        test += f" and {a}.flags.c_contiguous"
    # the prebuilt code would write into a read-only array (numba's JIT refuses to compile it)
    return test if const else test + f" and {a}.flags.writeable"


def signature_checker(signature: str) -> Callable[[tuple], bool]:
    """A function telling whether an argument tuple matches ``signature`` (numba's syntax)."""
    args = split_signature(signature)
    env: dict[str, Any] = {
        "_ndarray": np.ndarray,
        "_integral": (int, np.integer),
        "_real": (int, float, np.integer, np.floating),
    }
    conditions = [_condition(i, arg, env) for i, arg in enumerate(args)]
    names = ", ".join(f"a{i}" for i in range(len(args))) + ("," if len(args) == 1 else "")
    # generated once per kernel, as dataclasses generates __init__: one expression is several
    # times faster than a loop over per-argument checks, and a hot kernel is called per step
    source = (
        f"def accepts(args):\n"
        f"    if len(args) != {len(args)}:\n"
        f"        return False\n"
        f"    {names} = args\n"
        f"    return {' and '.join(conditions) or 'True'}\n"
    )
    exec(source, env)
    return env["accepts"]


def _find_kernel(module: str, qualname: str) -> Any:
    return getattr(importlib.import_module(module), qualname)


class AotKernel:
    """A kernel of a module whose ahead-of-time build is fresh: calls go to the prebuilt
    function when the arguments match its signature, else to numba (compiled on first use)."""

    def __init__(
        self, py_func: Callable, options: dict[str, Any], export: Callable | None, signature: str
    ) -> None:
        functools.update_wrapper(self, py_func)
        self.py_func = py_func
        self._options = options
        self._export = export
        self._accepts = signature_checker(signature) if export is not None else None
        self._dispatcher: Any = None

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        if self._export is not None and not kwargs and self._accepts(args):
            return self._export(*args)
        return self.dispatcher(*args, **kwargs)

    @property
    def prebuilt(self) -> Callable | None:
        """The ahead-of-time function (None for a kernel built without a signature)."""
        return self._export

    @property
    def dispatcher(self) -> Any:
        """numba's dispatcher for the kernel, created (and numba imported) on first use."""
        if self._dispatcher is None:
            from concic.core import jit_numba

            self._dispatcher = jit_numba.compile_kernel(self.py_func, self._options)
        return self._dispatcher

    def trusted(self, *args: Any) -> Callable:
        """The function to call with arguments of the same types and layouts as ``args``,
        checked once here instead of at every call."""
        if self._export is not None and self._accepts(args):
            return self._export
        return self.dispatcher

    def __reduce__(self) -> tuple:
        return (_find_kernel, (self.py_func.__module__, self.py_func.__qualname__))

    def __repr__(self) -> str:
        kind = "prebuilt" if self._export is not None else "JIT on first use"
        return f"<kernel {self.py_func.__module__}.{self.py_func.__qualname__} ({kind})>"


def trusted(compiled: Any, *args: Any) -> Callable:
    """What to call for arguments like ``args``: the prebuilt function where ``compiled`` has
    one that accepts them, else ``compiled`` itself (a numba dispatcher checks at each call)."""
    return compiled.trusted(*args) if isinstance(compiled, AotKernel) else compiled


def kernel(fn: Callable | None = None, /, *, aot: str | None = None, **options: Any) -> Any:
    """A compiled kernel (module docstring): ``@kernel``, ``@kernel(inline="always")``, or
    ``@kernel(aot="f8[:, ::1], b1, f8")`` to build it ahead of time for those argument types.

    ``cache`` is not an option here: JIT compilations are always cached on disk.
    """
    if "cache" in options:
        raise TypeError("kernel() always caches (with its dependency stamp): drop `cache`")
    if aot is not None:
        signature_checker(aot)  # a malformed signature fails where it is written
        if options:  # pycc compiles with its own flags: an option would be dropped silently
            raise TypeError(f"kernel(aot=...) takes no compiler options, got {sorted(options)}")

    def wrap(f: Callable) -> Any:
        exports = _aot_exports(f.__module__)
        if exports is not None:
            return AotKernel(f, options, exports.get(f.__name__) if aot else None, aot or "")
        from concic.core import jit_numba

        compiled = jit_numba.compile_kernel(f, options)
        if aot is not None and hasattr(compiled, "py_func"):
            compiled.aot_signature = aot  # what the ahead-of-time build exports
        return compiled

    return wrap if fn is None else wrap(fn)


def __getattr__(name: str) -> Any:
    # the intrinsic lives with numba: a kernel module names it as `jit.call_void_pp` in a
    # kernel's body, which only a JIT compilation (or the build) resolves
    if name == "call_void_pp":
        from concic.core import jit_numba

        return jit_numba.call_void_pp
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
