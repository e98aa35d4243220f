"""Helpers of the fuzz tests (checkpoint loaders, .map parser): byte mutations and the
example budget.

CI runs each fuzz test with its default number of examples (a few seconds); set
``GROWSNN_FUZZ_EXAMPLES`` to run thousands, e.g.
``GROWSNN_FUZZ_EXAMPLES=5000 python -m pytest -k fuzz`` (docs/reliability.md).
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

#: One mutation: (operation, position, byte value).
MUTATION = st.one_of(
    st.tuples(st.just("set"), st.integers(0, 10**9), st.integers(0, 255)),
    st.tuples(st.just("xor"), st.integers(0, 10**9), st.integers(1, 255)),
    st.tuples(st.just("cut"), st.integers(0, 10**9), st.just(0)),
    st.tuples(st.just("insert"), st.integers(0, 10**9), st.integers(0, 255)),
)


def examples(default: int) -> int:
    """The number of examples of a fuzz test: ``GROWSNN_FUZZ_EXAMPLES`` if set, else
    ``default`` (what CI runs)."""
    return int(os.environ.get("GROWSNN_FUZZ_EXAMPLES", default))


def fuzz_settings(default: int) -> settings:
    """Hypothesis settings of a fuzz test that reads a fixture built once per test:
    :func:`examples` of them, no deadline (a loader may be slow on a loaded machine)."""
    return settings(
        max_examples=examples(default),
        deadline=None,
        suppress_health_check=[HealthCheck.function_scoped_fixture],
    )


def mutate(data: bytes, mutations: list[tuple[str, int, int]], span: int | None = None) -> bytes:
    """``data`` with each mutation applied in turn; positions wrap into the first ``span``
    bytes (default: all of them)."""
    out = bytearray(data)
    span = len(data) if span is None else span
    for op, where, value in mutations:
        pos = where % max(min(span, len(out)), 1)
        if op == "set" and out:
            out[pos] = value
        elif op == "xor" and out:
            out[pos] ^= value
        elif op == "cut":
            del out[pos:]
        else:
            out.insert(pos, value)
    return bytes(out)
