"""quick_init: the per-cycle records build what the dataclass __init__ builds, and stay frozen."""

from __future__ import annotations

import dataclasses
import importlib
import inspect
from typing import Any

import pytest

from p2dx_bridge.errors import ProtocolError
from p2dx_bridge.sip import Sip, SipTail
from p2dx_records import quick_init

# every module whose records use quick_init
_MODULES = (
    "p2dx_bridge.framing",
    "p2dx_bridge.sip",
    "p2dx_bridge.commands",
    "fusion_runtime.records",
    "fusion_runtime.fusion.supervisor",
    "fusion_runtime.fusion.perception",
    "fusion_runtime.fusion.controllers.base",
)


# values the generic samples would put out of a field's range
_OVERRIDES: dict[tuple[str, str], Any] = {("Sip", "packet_type"): 0x32}


def _quick_classes() -> list[type]:
    out = []
    for name in _MODULES:
        module = importlib.import_module(name)
        for value in vars(module).values():
            if (isinstance(value, type) and value.__module__ == name
                    and hasattr(vars(value).get("__init__"), "dataclass_init")):
                out.append(value)
    return out


def _sample(annotation: str, k: int) -> Any:
    """A value the annotation admits and every __post_init__ here accepts (k varies it)."""
    if "None" in annotation:
        return None
    for prefix, value in (("tuple", ()), ("frozenset", frozenset()), ("bool", k % 2 == 0),
                          ("int", k), ("float", k + 0.5), ("str", f"s{k}"),
                          ("SipTail", SipTail.ARCOS), ("bytes", bytes([k]))):
        if annotation.startswith(prefix):
            return value
    raise AssertionError(f"no sample for {annotation}")


def test_the_hot_records_use_it() -> None:
    names = {cls.__qualname__ for cls in _quick_classes()}
    assert {"Frame", "Sip", "SonarReading", "ClientCommand", "CycleRecord", "ControllerOutput",
            "StateSample", "CommandSample", "SupervisorDecision", "Percept", "WallEstimate",
            "CorridorEstimate", "Pose", "ControllerCommand", "Heading"} <= names


@pytest.mark.parametrize("cls", _quick_classes(), ids=lambda c: c.__qualname__)
def test_same_signature_same_object_still_frozen(cls: type) -> None:
    init = vars(cls)["__init__"]
    stock = init.dataclass_init
    assert inspect.signature(init) == inspect.signature(stock)
    fields = dataclasses.fields(cls)
    values = [_OVERRIDES.get((cls.__qualname__, f.name), _sample(str(f.type), k + 1))
              for k, f in enumerate(fields)]
    quick = cls(*values)
    reference: Any = object.__new__(cls)
    stock(reference, *values)
    assert quick == reference
    assert [getattr(quick, f.name) for f in fields] == values
    assert cls(**{f.name: v for f, v in zip(fields, values, strict=True)}) == reference
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(quick, fields[0].name, values[0])


def test_defaults_and_post_init_still_apply() -> None:
    sip = Sip(0x32, 1, 2, 3, 4, 5, 120, 0, 0, 0, 0, (), 0, 0, 0, 0, 0)
    assert (sip.tail, sip.temperature, sip.uc_time_ms) == (SipTail.ARCOS, -127, None)
    with pytest.raises(ProtocolError, match="xpos"):
        Sip(0x32, 70000, 2, 3, 4, 5, 120, 0, 0, 0, 0, (), 0, 0, 0, 0, 0)
    with pytest.raises(TypeError):
        Sip(0x32, 1)  # type: ignore[call-arg]


def test_refuses_what_it_cannot_build_exactly() -> None:
    @dataclasses.dataclass(frozen=True)
    class NoSlots:
        a: int

    @dataclasses.dataclass(slots=True)
    class NotFrozen:
        a: int

    @dataclasses.dataclass(frozen=True, slots=True)
    class Factory:
        a: list[int] = dataclasses.field(default_factory=list)

    @dataclasses.dataclass(frozen=True, slots=True)
    class Hidden:
        a: int = dataclasses.field(default=0, init=False)

    @dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
    class KeywordOnly:
        a: int

    for cls in (NoSlots, NotFrozen, Factory, Hidden, KeywordOnly):
        with pytest.raises(TypeError, match=cls.__qualname__):
            quick_init(cls)
