"""The compiled kernels: one compilation each, whatever form of arrays callers pass."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import numpy as np

from wamt import compiled, fusion, identity, joint_fusion, mirror, node, temporal
from wamt.benchmark import Scene
from wamt.evaluation import evaluate
from wamt.merge import strategy
from wamt.scenario import load_scenario
from wamt.warmup import warm_up

KERNELS = [node._arrange, mirror._decide, joint_fusion._fuse, temporal._kalman, fusion._hold, fusion._place,
           fusion._follow, fusion._find_astray, fusion._zero_if_turning, fusion._relabel, identity._centres,
           identity._nearest, identity._move, identity._sizes_into, identity._learn_sizes, identity._confirm_clear]


def test_every_entry_point_is_a_kernel_and_warm_up_compiles_each_once():
    assert all(isinstance(k, compiled.Kernel) for k in KERNELS)
    warm_up()
    assert [len(k.compiled.signatures) for k in KERNELS] == [1] * len(KERNELS)


def test_a_first_start_says_it_is_compiling_before_the_wait(tmp_path):
    """An empty numba cache, as on a fresh install: the wait is announced, then timed."""
    out = subprocess.run(
        [sys.executable, "-c", "import logging; logging.basicConfig(level=logging.INFO); "
         "from wamt.warmup import warm_up; warm_up()"],
        capture_output=True, text=True, timeout=300, env={**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)},
    )
    assert out.returncode == 0, out.stderr
    announced, timed = out.stderr.find("compiling the merge kernels"), out.stderr.find("compiled the merge")
    assert 0 <= announced < timed, out.stderr


def test_read_only_and_sliced_arrays_reuse_the_one_compilation():
    @compiled.Kernel
    def total(a, out):
        for i in range(a.size):
            out[0] += a[i]

    data = np.arange(10.0)
    frozen = data.copy()
    frozen.setflags(write=False)
    sums = [np.zeros(1) for _ in range(3)]
    total(data, sums[0])
    total(frozen, sums[1])
    total((np.arange(20.0) / 2.0)[::2], sums[2])
    assert [s[0] for s in sums] == [45.0, 45.0, 45.0]
    assert len(total.compiled.signatures) == 1
    assert total.slow_calls == 2


def test_a_sliced_output_gets_what_the_kernel_wrote():
    @compiled.Kernel
    def fill(values, out):
        for i in range(out.size):
            out[i] = values[i] * 2.0

    target = np.zeros(20)
    fill(np.arange(10.0), target[::2])
    assert target[::2].tolist() == [2.0 * i for i in range(10)]
    assert not target[1::2].any()


def test_a_merge_of_one_view_compiles_nothing_new():
    # One view's sensor fields are read-only rows of the node's table, contiguous where many views' are
    # not: either would have been a new compilation in the middle of a run.
    warm_up()
    before = [len(k.compiled.signatures) for k in KERNELS]
    scene = Scene(1, 1, seed=4)
    node = scene.node(strategy("wamt"))
    for round_ in range(80):
        for frame in scene.frames(round_):
            node.submit(frame, scene.time(round_))
    assert [len(k.compiled.signatures) for k in KERNELS] == before


def test_merges_pass_every_kernel_its_arrays_in_the_one_form():
    """A call with an array in another form costs numba's refusal (half a millisecond) before the copy:
    people walking from room to room (handed over, out of sight, back) must cause none."""
    warm_up()
    before = [k.slow_calls for k in KERNELS]
    scenario = dataclasses.replace(load_scenario("room-to-room"), duration_s=20.0)
    evaluate(scenario, ["wamt"])
    scene = Scene(16, 8)
    node = scene.node(strategy("wamt"))
    for round_ in range(40):
        for frame in scene.frames(round_):
            node.submit(frame, scene.time(round_))
    assert [k.slow_calls for k in KERNELS] == before
