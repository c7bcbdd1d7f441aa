"""numba's side of ``concic.core.jit``: the stamped disk cache, the intrinsic, the proxy type.

Imported only when something has to be compiled in this process (no fresh
ahead-of-time build of the kernel's module, ``CONCIC_JIT=1``, or the ahead-of-time
build itself): importing numba and setting up its compiler is most of a
short run's fixed cost, which a process running only prebuilt kernels never pays.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba
from llvmlite import ir
from numba import types
from numba.core import caching
from numba.core.typing.typeof import typeof
from numba.extending import intrinsic, typeof_impl

from concic.core.jit import AotKernel, dependency_stamp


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


def compile_kernel(f: Callable, options: dict[str, Any]) -> Any:
    """``numba.njit(**options)(f)`` with the stamped disk cache (``concic.core.jit``)."""
    dispatcher = numba.njit(**options)(f)
    # NUMBA_DISABLE_JIT gives back the Python function: nothing to cache
    if isinstance(getattr(dispatcher, "_cache", None), caching.NullCache):
        dispatcher._cache = _StampedCache(f)
    return dispatcher


@typeof_impl.register(AotKernel)
def _typeof_aot_kernel(value: AotKernel, context: Any) -> Any:
    # a kernel compiled here that calls a prebuilt one compiles the callee's Python source
    # into itself, as it would call any njit function
    return typeof(value.dispatcher, context)


@intrinsic
def call_void_pp(typingctx, address, a, b):
    """Call the C function ``void f(void *, void *)`` at ``address`` with the pointers a, b.

    All three are integers (addresses), so a kernel calling it can be cached or built
    ahead of time: nothing process-specific ends up in the machine code.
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
