"""The event classes of `protocols.mavlink.events` (built by `event_class`) behave exactly as the same
classes built by ``@dataclass(frozen=True, slots=True, kw_only=True)``: the reference here is rebuilt
from each class's own fields with `dataclasses.make_dataclass`."""

from __future__ import annotations

import copy
import dataclasses
import inspect
import math
import pickle
from collections.abc import Callable

import pytest

from protocols.mavlink import events as ev

EVENT_CLASSES = list({c: None for c in vars(ev).values()     # once each (Event is MavlinkEvent)
                      if isinstance(c, type) and issubclass(c, ev.MavlinkEvent)})

SAMPLES: dict[str, object] = {"int": 7, "float": 0.25, "str": "ARM", "bytes": b"\x01\x02", "Vec3": (1.0, -2.0, 0.5),
                              "Quat": (1.0, 0.0, 0.0, 0.0), "tuple[float, ...]": (0.5,) * 16}


def sample(cls: type) -> ev.MavlinkEvent:
    """An instance with every field set, required ones from SAMPLES, defaults moved off their value."""
    values: dict[str, object] = {}
    for f in dataclasses.fields(cls):
        if f.default is dataclasses.MISSING:
            values[f.name] = SAMPLES[str(f.type)]
        elif isinstance(f.default, int) and not isinstance(f.default, bool):
            values[f.name] = f.default + 1
    made: ev.MavlinkEvent = cls(**values)
    return made


def reference_class(cls: type, base: type | None = None) -> type:
    """The same fields (names, types, defaults, order) in a frozen slotted kw-only dataclass, over the
    reference of the base class as the event class is over `MavlinkEvent`."""
    inherited = {f.name for f in dataclasses.fields(base)} if base is not None else set()
    specs = [(f.name, f.type, dataclasses.field(default=f.default)) if f.default is not dataclasses.MISSING
             else (f.name, f.type) for f in dataclasses.fields(cls) if f.name not in inherited]
    namespace = {"__post_init__": cls.__post_init__} if hasattr(cls, "__post_init__") else {}
    ref: type = dataclasses.make_dataclass(cls.__name__, specs, bases=(base,) if base is not None else (),
                                           frozen=True, slots=True, kw_only=True, namespace=namespace)
    ref.__qualname__ = cls.__qualname__
    return ref


REFERENCE_BASE = reference_class(ev.MavlinkEvent)


def raised_by(action: Callable[[object], None], target: object) -> type[BaseException] | None:
    try:
        action(target)
    except (TypeError, AttributeError, dataclasses.FrozenInstanceError) as exc:  # the type is compared
        return type(exc)
    return None


def test_every_event_class_is_checked() -> None:
    assert len(EVENT_CLASSES) >= 35
    assert ev.Heartbeat in EVENT_CLASSES and ev.MavlinkEvent in EVENT_CLASSES


@pytest.mark.parametrize("cls", EVENT_CLASSES, ids=lambda c: c.__name__)
def test_event_class_behaves_as_its_dataclass(cls: type) -> None:
    ref = REFERENCE_BASE if cls is ev.MavlinkEvent else reference_class(cls, REFERENCE_BASE)
    event = sample(cls)
    values = {f.name: getattr(event, f.name) for f in dataclasses.fields(cls)}
    twin = ref(**values)
    assert [(f.name, f.type, f.default, f.kw_only) for f in dataclasses.fields(cls)] == \
        [(f.name, f.type, f.default, f.kw_only) for f in dataclasses.fields(ref)]
    assert repr(event) == repr(twin)
    if all(f.default is not dataclasses.MISSING for f in dataclasses.fields(cls)):
        assert repr(cls()) == repr(ref()) and hash(cls()) == hash(ref())
    assert hash(event) == hash(twin)
    assert str(inspect.signature(cls)) == str(inspect.signature(ref))
    assert cls.__match_args__ == ref.__match_args__
    assert cls.__slots__ == ref.__slots__ and not hasattr(event, "__dict__")
    assert repr(cls.__dataclass_params__) == repr(ref.__dataclass_params__)   # type: ignore[attr-defined]
    # equality: by value, only within one class, NotImplemented for anything else
    same = cls(**values)
    assert event == same and hash(event) == hash(same)
    assert (event != same) is False
    first = dataclasses.fields(cls)[0].name
    changed = dataclasses.replace(event, **{first: getattr(event, first) + 1})
    assert changed != event and isinstance(changed, cls)
    assert event.__eq__(twin) is NotImplemented and event != twin
    assert event.__eq__(object()) is NotImplemented
    # frozen, also after a round trip through pickle and copy
    for action in (lambda e: setattr(e, first, 1), lambda e: delattr(e, first)):
        with pytest.raises(dataclasses.FrozenInstanceError):
            action(event)
    for action in (lambda e: setattr(e, "no_such_field", 1), lambda e: delattr(e, "no_such_field")):
        assert raised_by(action, event) == raised_by(action, twin)   # whatever dataclasses does, the same
    for again in (pickle.loads(pickle.dumps(event)), copy.copy(event), copy.deepcopy(event)):
        assert type(again) is cls and repr(again) == repr(event)   # (a NaN from pickle is a new object)
    assert copy.copy(event) == event and copy.deepcopy(event) == event
    assert dataclasses.asdict(event) == dataclasses.asdict(twin)
    assert dataclasses.is_dataclass(event) and isinstance(event, ev.MavlinkEvent)


def test_nan_fields_compare_as_the_generated_eq_does() -> None:
    """The generated ``__eq__`` compares tuples: a NaN field equals itself only as the same object."""
    nan_command = ev.CommandInt(command=400)
    assert nan_command == ev.CommandInt(command=400)        # the default tuple: the same NaN objects
    assert ev.CommandInt(command=400, z=math.nan) != ev.CommandInt(command=400, z=float("nan"))
