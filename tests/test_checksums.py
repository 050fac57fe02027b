"""Every method's result is unchanged, bit for bit, against tests/data/checksums.json (see checksums.py).

A change meant to change results regenerates the file (``.venv/bin/python tests/checksums.py --write``)
and says in its commit message which results changed and why.
"""

from __future__ import annotations

import json

import pytest

import checksums

WANT = json.loads(checksums.FILE.read_text())


@pytest.fixture(scope="module")
def got() -> dict:
    return checksums.compute(only=set(WANT))


def test_every_recorded_case_is_computed(got):
    ci_keys = {k for k, _ in checksums.cases()}
    assert ci_keys <= set(WANT), sorted(ci_keys - set(WANT))
    assert set(got) == ci_keys


def test_results_are_bit_identical(got):
    changed = {k: (WANT[k], v) for k, v in got.items() if WANT[k] != v}
    assert not changed, "\n".join(f"{k}: {a} -> {b}" for k, (a, b) in changed.items())
