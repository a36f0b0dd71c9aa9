"""A quicker ``__init__`` for the frozen, slotted dataclasses built on every control cycle.

A frozen dataclass's generated ``__init__`` stores each field with
``object.__setattr__(self, name, value)``: a global lookup, an attribute lookup and a call
with a name to resolve, per field. The records of a cycle (the SIP, its sonar readings, the
percept, the four controller outputs, the cycle record) have about a hundred fields between
them, and their construction was a tenth of a batch mission's time.

:func:`quick_init` replaces that ``__init__`` with one of the same signature (names, order,
defaults, annotations) that stores each field through its slot descriptor, bound once when
the class is decorated; ``__post_init__`` still runs last. Instances stay frozen: assigning a
field afterwards raises ``FrozenInstanceError`` as before. The stock ``__init__`` stays
reachable as ``cls.__init__.dataclass_init`` (tests compare the two).
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

__all__ = ["quick_init"]

_T = TypeVar("_T")


def quick_init(cls: type[_T]) -> type[_T]:
    """Give the frozen, slotted dataclass ``cls`` the quicker ``__init__`` (see the module).

    Raises TypeError for a class it cannot serve exactly: not a frozen dataclass with slots,
    or with a field that has a default factory, is left out of ``__init__``, is keyword-only,
    or is an InitVar.
    """
    params = getattr(cls, "__dataclass_params__", None)
    if params is None or not params.frozen or "__slots__" not in cls.__dict__:
        raise TypeError(f"{cls.__qualname__}: quick_init needs @dataclass(frozen=True, slots=True)")
    fields = dataclasses.fields(cls)  # type: ignore[arg-type]
    if len(fields) != len(cls.__dataclass_fields__):  # type: ignore[attr-defined]
        raise TypeError(f"{cls.__qualname__}: quick_init does not handle InitVar or ClassVar fields")
    for f in fields:
        if not f.init or f.kw_only or f.default_factory is not dataclasses.MISSING:
            raise TypeError(f"{cls.__qualname__}.{f.name}: quick_init needs a plain init field"
                            " (no default factory, init=False or kw_only)")
    env: dict[str, Any] = {}
    args: list[str] = []
    for f in fields:
        env[f"_set_{f.name}"] = getattr(cls, f.name).__set__  # the slot's own descriptor
        if f.default is dataclasses.MISSING:
            args.append(f.name)
        else:
            env[f"_default_{f.name}"] = f.default
            args.append(f"{f.name}=_default_{f.name}")
    body = [f"  _set_{f.name}(self, {f.name})" for f in fields]
    if hasattr(cls, "__post_init__"):
        body.append("  self.__post_init__()")
    names = ", ".join(env)
    source = (f"def _make({names}):\n def __init__(self, {', '.join(args)}):\n"
              + "\n".join(body or ["  pass"]) + "\n return __init__\n")
    namespace: dict[str, Any] = {}
    exec(source, namespace)  # the same technique dataclasses uses to build its own __init__
    stock = cls.__init__
    init = namespace["_make"](**env)
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__module__ = cls.__module__
    init.__annotations__ = dict(getattr(stock, "__annotations__", {}))
    init.__doc__ = stock.__doc__
    init.dataclass_init = stock
    cls.__init__ = init  # type: ignore[method-assign]
    return cls
