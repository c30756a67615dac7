"""A short, deterministic fuzz run of every decoder of untrusted bytes (``bench/fuzz.py`` runs
them for minutes): each input either decodes or raises the decoder's documented error."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings

from tests.fuzz.targets import TARGETS

#: Examples per target, about 10 s in all (the edge's weight loader builds a network each).
EXAMPLES = {"mcap": 200, "records": 200, "json": 200, "safetensors": 60, "image": 120}
#: Targets whose decoder (owned elsewhere) still has a finding: name -> the finding.
XFAIL: dict[str, str] = {}
#: A numpy overflow warning out of a decoder is a finding too (it means an unchecked value).
pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")


def _param(name: str) -> object:
    if name in XFAIL:
        return pytest.param(name, marks=pytest.mark.xfail(reason=XFAIL[name], strict=False))
    return name


@pytest.mark.parametrize("name", [_param(n) for n in TARGETS])
def test_each_input_decodes_or_raises_the_documented_error(name: str) -> None:
    target = TARGETS[name]

    @settings(
        max_examples=EXAMPLES.get(name, 300),
        derandomize=True,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    @given(target.strategy())
    def check(value: object) -> None:
        target.run(value)

    check()
