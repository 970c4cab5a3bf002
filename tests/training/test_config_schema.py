"""The typed-config machinery: annotations and bounds become checks with messages, and the factories use it."""
from __future__ import annotations

import dataclasses

import pytest

from torchrl_fluid.training.agent import MetaSACConfig
from torchrl_fluid.training import make_buffer, make_collector
from torchrl_fluid.training.config import AgentConfig, ConfigError, as_plain, option, parse, section
from torchrl_fluid.training.config.sections import frozen


@frozen
class Inner:
    rate: float = option(0.5, gt=0, le=1)
    mode: str = option("a", choices=("a", "b"))


@frozen
class Outer:
    count: int = option(ge=1)
    sizes: tuple[int, ...] = option((1,), ge=1, nonempty=True)
    pair: tuple[int, int] | None = None
    flag: bool | str = option(False, choices=("auto",))
    names: dict[str, str] = option({})
    inner: Inner = section(Inner)
    maybe: Inner | None = None

    def checks(self, at):
        if self.count > 10 and self.inner.mode == "b":
            yield f"{at('count')} must be <= 10 when {at('inner.mode')}=b; got {self.count}"


def test_valid_values_are_typed_and_defaults_filled():
    out = parse(Outer, {"count": 3, "sizes": [2, 3], "pair": [1, 2], "flag": "auto", "names": {"x": "y"},
                        "inner": {"rate": 1}})
    assert out == Outer(count=3, sizes=(2, 3), pair=(1, 2), flag="auto", names={"x": "y"}, inner=Inner(rate=1.0))
    assert isinstance(out.inner.rate, float) and out.maybe is None
    assert parse(Outer, out) is out  # a parsed config passes through
    assert as_plain(out) == {"count": 3, "sizes": [2, 3], "pair": [1, 2], "flag": "auto", "names": {"x": "y"},
                             "inner": {"rate": 1.0, "mode": "a"}}  # null defaults left out
    assert parse(Outer, as_plain(out)) == out
    with pytest.raises(dataclasses.FrozenInstanceError):
        out.count = 4


@pytest.mark.parametrize("data, message", [
    ({}, "the config needs a 'count' (an int >= 1)"),
    ({"count": True}, "count must be an int >= 1; got True"),  # a bool is not an int
    ({"count": 0}, "count must be >= 1; got 0"),
    ({"count": 1, "sizes": []}, "sizes must be a non-empty list, each an int >= 1; got []"),
    ({"count": 1, "sizes": [1, -2]}, "sizes[1] must be >= 1; got -2"),
    ({"count": 1, "sizes": 3}, "sizes must be a non-empty list, each an int >= 1; got 3"),
    ({"count": 1, "pair": [1, 2, 3]}, "pair must be a list of 2, each an int; got [1, 2, 3]"),
    ({"count": 1, "flag": "on"}, "flag must be true, false, or one of ('auto',); got 'on'"),
    ({"count": 1, "names": {"x": 2}}, "names.x must be a string; got 2"),
    ({"count": 1, "inner": {"rate": 0}}, "inner.rate must be in (0, 1]; got 0"),
    ({"count": 1, "inner": {"rate": float("nan")}}, "inner.rate must be a number in (0, 1]; got nan"),
    ({"count": 1, "inner": {"mode": "c"}}, "inner.mode must be one of ('a', 'b'); got 'c'"),
    ({"count": 1, "inner": 5}, "inner must be a mapping with keys ['rate', 'mode']; got 5"),
    ({"count": 1, "maybe": {"rat": 1}}, "maybe has unknown keys ['rat']; valid keys: ['mode', 'rate']"),
    ({"count": 11, "inner": {"mode": "b"}}, "count must be <= 10 when inner.mode=b; got 11"),
    ([1], "the config must be a mapping with keys ['count', 'sizes', 'pair', 'flag', 'names', 'inner', 'maybe']"),
])
def test_each_bad_value_is_one_problem_naming_it(data, message):
    with pytest.raises(ConfigError) as info:
        parse(Outer, data)
    assert len(info.value.problems) == 1 and info.value.problems[0].startswith(message), info.value.problems


def test_a_section_path_prefixes_every_key():
    with pytest.raises(ValueError, match=r"^outer\.inner\.rate must be in \(0, 1\]; got 2$"):
        parse(Outer, {"count": 1, "inner": {"rate": 2}}, "outer")


def test_agent_section_lists_exactly_the_agents_options():
    """algo.agent takes every MetaSACConfig field but use_context (which algo.use_context sets)."""
    agent_fields = {f.name for f in dataclasses.fields(MetaSACConfig)} - {"use_context"}
    assert {f.name for f in dataclasses.fields(AgentConfig)} == agent_fields


def test_factories_check_their_section_with_the_same_messages():
    with pytest.raises(ValueError, match=r"buffer.capacity must be >= 1; got 0"):
        make_buffer({"capacity": 0}, env=None, agent=None)
    with pytest.raises(ValueError, match=r"buffer has unknown keys \['size'\]"):
        make_buffer({"capacity": 8, "size": 3}, env=None, agent=None)
    with pytest.raises(ValueError, match=r"collector.ray_options must be a mapping; got 3"):
        make_collector({"kind": "ray", "ray_options": 3}, None, None, frames_per_batch=1, total_frames=1)
