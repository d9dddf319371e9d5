"""Inside :func:`solver.numerics.heap.reused_heap` a large block freed and allocated again reuses its pages;
outside it (before and after) each one is mapped and faulted in anew."""

from __future__ import annotations

import resource
import sys

import numpy as np
import pytest

from solver.numerics import heap
from solver.numerics.heap import reused_heap

pytestmark = pytest.mark.skipif(heap._LIBC is None or not sys.platform.startswith("linux"), reason="glibc only")


def _faults_of_large_blocks(times: int = 4) -> int:
    """Minor page faults of allocating, filling and freeing a 64 MB array ``times`` times."""
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(times):
        block = np.ones(8_000_000)
        del block
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


def test_a_freed_large_block_is_reused_inside_and_mapped_anew_outside() -> None:
    outside = _faults_of_large_blocks()
    with reused_heap():
        _faults_of_large_blocks(1)  # the heap grows once
        inside = _faults_of_large_blocks()
    after = _faults_of_large_blocks()
    # inside, the grown heap's pages serve every allocation; outside, each one faults its pages in
    assert inside < outside / 4
    assert after > 4 * inside


def test_the_settings_are_restored_when_the_block_raises() -> None:
    with pytest.raises(RuntimeError), reused_heap():
        raise RuntimeError("inside")
    assert _faults_of_large_blocks() > 2 * _faults_of_large_blocks(1) > 0
