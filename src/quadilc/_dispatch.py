"""Compile-time dispatch on a kernel bundle's type: how the compiled core stays open.

The closed-loop period (:mod:`quadilc.sim.loop`) calls a few generic kernel functions,
``plant_period(plant, ...)``, ``controller_step(controller, ...)`` and so on, whose first
argument is a *bundle*: a ``NamedTuple`` of named parameters and arrays. Each plant, loop law
or controller registers its own implementation for its own bundle class with
:func:`implements`, in its own module; numba picks the implementation while compiling, from
the bundle's type. So adding a plant or a controller touches its own module and the
registry, never the loop, and the compiled result is cached like any other kernel (passing
functions as arguments, the alternative, defeats numba's cache).
"""

from __future__ import annotations

import inspect
import re
import warnings
from collections.abc import Callable
from typing import Any

from numba import types
from numba.core.errors import NumbaIRAssumptionWarning
from numba.extending import overload


def implements(stub: Callable[..., Any], bundle: type, *, nrt: bool = True,
               inline: bool = False) -> Callable[[Callable[..., Any]], Any]:
    """Register the decorated function as ``stub``'s implementation for ``bundle`` arguments.

    ``stub`` is a plain function that documents the generic signature; its first argument
    selects the implementation. The decorated function keeps the same signature and is
    compiled by numba when a kernel calls ``stub`` with a ``bundle`` instance first.

    ``nrt=False`` compiles it without numba's reference counting: for an implementation that
    allocates nothing. Every read of a nested bundle field (``law.mpc``) otherwise costs an
    atomic increment and decrement per array inside it, which measured about half of a full
    control step (docs/architecture.md).

    ``inline=True`` inlines it into its caller's IR: a call passes every array of the
    bundles it is given, field by field, which for a loop law's bundle (its QP and work
    arrays) cost more than the law's own arithmetic (docs/architecture.md, "Calls").
    """
    options: dict[str, Any] = {"cache": True} if nrt else {"cache": True, "_nrt": False}

    def register(impl: Callable[..., Any]) -> Callable[..., Any]:
        def typer(*args: Any) -> Callable[..., Any] | None:
            first = args[0]
            if (isinstance(first, types.BaseNamedTuple)
                    and getattr(first, "instance_class", None) is bundle):
                return impl
            return None

        typer.__signature__ = inspect.signature(impl)  # type: ignore[attr-defined]
        if inline:
            # numba's SSA pass, on Python 3.11, flags the variables an inlined overload
            # defines in a branch as out of scope (numba issues 7802 and 9489): a pedantic
            # check, not an error; the inlined kernels are tested bit for bit against the
            # pinned trials. Silenced for this implementation's own variables only.
            warnings.filterwarnings("ignore", category=NumbaIRAssumptionWarning,
                                    message=rf"variable '{re.escape(impl.__name__)}_v")
        overload(stub, jit_options=options, strict=False,  # type: ignore[arg-type]
                 inline="always" if inline else "never")(typer)
        return impl

    return register


def entry_point(dispatcher: Any, *args: Any) -> Callable[..., Any]:
    """``dispatcher``'s compiled entry point for the types of ``args`` (compiled or loaded
    from the cache now), or ``dispatcher`` itself when numba offers none.

    Calling the entry point skips numba's typing of every argument at every call, which for
    the nested bundles of the closed loop costs several µs a call from Python. It trusts
    the types blindly: the caller must pass arguments of exactly the types of ``args``.
    """
    sig = tuple(dispatcher.typeof_pyval(a) for a in args)
    dispatcher.compile(sig)
    compiled = dispatcher.overloads.get(sig)
    entry = getattr(compiled, "entry_point", None)
    return entry if entry is not None else dispatcher  # type: ignore[no-any-return]
