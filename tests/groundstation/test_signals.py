"""`direct_init` (groundstation/signals.py): the records' `__init__`s against their dataclass
fields, and the dataclass behaviour they keep."""

from __future__ import annotations

import dataclasses
import inspect
import pickle

import numpy as np
import pytest

from groundstation.flight.failsafe import LinkStatus, Verdict
from groundstation.flight.links import LinkHealth
from groundstation.loop import Decision, Tick
from groundstation.signals import ControlOutput, RcCommand, Setpoint, SystemState, direct_init

RECORDS = (
    SystemState,
    Setpoint,
    ControlOutput,
    RcCommand,
    Tick,
    Decision,
    LinkStatus,
    Verdict,
    LinkHealth,
)


@pytest.mark.parametrize("cls", RECORDS, ids=lambda c: c.__name__)
def test_init_takes_exactly_the_fields_in_order_with_their_defaults(cls: type) -> None:
    params = list(inspect.signature(cls.__init__).parameters.values())[1:]
    fields = dataclasses.fields(cls)
    assert [p.name for p in params] == [f.name for f in fields]
    for p, f in zip(params, fields, strict=True):
        assert p.kind is inspect.Parameter.POSITIONAL_OR_KEYWORD
        assert p.default == (
            inspect.Parameter.empty if f.default is dataclasses.MISSING else f.default
        )


def _example(cls: type) -> object:
    """An instance with a distinct value in every field (by keyword)."""
    return cls(**{f.name: (f.name, k) for k, f in enumerate(dataclasses.fields(cls))})


@pytest.mark.parametrize("cls", RECORDS, ids=lambda c: c.__name__)
def test_records_stay_frozen_dataclasses(cls: type) -> None:
    x = _example(cls)
    for k, f in enumerate(dataclasses.fields(cls)):
        assert getattr(x, f.name) == (f.name, k)
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(x, dataclasses.fields(cls)[0].name, 0.0)
    first = dataclasses.fields(cls)[0].name
    y = dataclasses.replace(x, **{first: "changed"})
    assert getattr(y, first) == "changed" and y != x
    assert dataclasses.replace(y, **{first: (first, 0)}) == x
    assert hash(x) == hash(_example(cls))
    assert pickle.loads(pickle.dumps(x)) == x
    assert repr(x).startswith(f"{cls.__name__}({first}=")


def test_defaults_apply() -> None:
    sp = Setpoint(1.0, np.zeros(3), np.array([1.0, 0.0, 0.0]))
    assert sp.v is None and sp.n_dot is None
    nan3 = np.full(3, np.nan)
    assert SystemState(0.0, 0.0, nan3, nan3, nan3, nan3, nan3, nan3, nan3, nan3).valid is True
    assert Decision() == Decision(True, None, None, False)


def test_direct_init_refuses_a_default_factory() -> None:
    @dataclasses.dataclass(frozen=True)
    class WithList:
        items: list = dataclasses.field(default_factory=list)

    with pytest.raises(TypeError, match=r"WithList\.items: direct_init takes no default_factory"):
        direct_init(WithList)
