"""A cancel reaches a build inside its long steps, not only between them (issue 24, "Jobs").

The build's long steps check for a cancel between chunks of work (:func:`vsynth.jobs.checkpoint`).
These tests ask for the cancel in the middle of each step and count what happens after it: the
step stops at its next check (no chunk of work after the request) and the build never reaches the
step after.  No clock is read: the chunk sizes that make "one chunk" short are checked at paper
scale below, and their seconds are measured in ``benchmarks/bench_build.py --cancel``.
"""

from __future__ import annotations

import numpy as np
import pytest

from vsynth.errors import Cancelled
from vsynth.jobs import cancel_check, checkpoint, checkpoints_passed, run

SMALL_BUILD = dict(n_states=120, n_components=40, n_dims=10)  # as tests/conftest.py's small_model

STEPS = ("features", "pca", "manifold", "states")


@pytest.mark.parametrize("step", STEPS)
def test_a_cancel_inside_each_step_stops_it_at_the_next_chunk(small_corpus, step):
    from vsynth.model import BuildConfig, build_job

    seen: list[str] = []
    state: dict = {}

    def progress(p):
        seen.append(p.step)
        if p.step == step and "start" not in state:
            state["start"] = checkpoints_passed()

    def cancelled():
        # the user presses Cancel after the step has done two chunks of its work
        if "asked" not in state and seen and seen[-1] == step and checkpoints_passed() - state["start"] >= 2:
            state["asked"] = checkpoints_passed()
        return "asked" in state

    with pytest.raises(Cancelled):
        run(build_job(small_corpus, BuildConfig(**SMALL_BUILD)), progress, cancelled)
    assert "asked" in state, f"the {step} step has fewer than two chunks between cancel checks"
    assert checkpoints_passed() - state["asked"] == 0  # not one more chunk of work after the request
    assert seen[-1] == step and STEPS.index(step) == max(STEPS.index(s) for s in seen if s in STEPS)


def test_without_a_cancel_the_checks_cost_nothing_and_change_nothing(small_corpus):
    from vsynth.model import BuildConfig, build_job

    n0 = checkpoints_passed()
    a = run(build_job(small_corpus, BuildConfig(**SMALL_BUILD)), cancelled=lambda: False)
    assert checkpoints_passed() - n0 > 50  # the build is cut into many chunks
    b = run(build_job(small_corpus, BuildConfig(**SMALL_BUILD)))
    np.testing.assert_array_equal(a.states.labels_, b.states.labels_)
    np.testing.assert_array_equal(a.manifold.Y_, b.manifold.Y_)


def test_checkpoint_raises_only_inside_a_cancelled_block():
    checkpoint()  # outside any job: counts only
    with cancel_check(lambda: False):
        checkpoint()
    with cancel_check(lambda: True), pytest.raises(Cancelled):
        checkpoint()
    checkpoint()  # the check is gone again


@pytest.mark.parametrize("work_per_row", [12_784 * 110, 28_833 * 110, 28_833 * 200, 1000 * 200, 4 * 12_784])
def test_chunks_stay_small_at_paper_scale(work_per_row):
    """The products of a paper-scale build (28,833 frames x 12,784 coordinates; D of 28,833^2) are cut
    into chunks of at most CHUNK_WORK multiply-adds."""
    from vsynth.stages.pca import CHUNK_WORK, chunk_rows

    rows = chunk_rows(work_per_row)
    assert rows >= 16 and (rows == 16 or rows * work_per_row <= CHUNK_WORK)


def test_chunked_least_squares_is_numpys():
    from vsynth.stages.pca import chunked_lstsq

    rng = np.random.default_rng(1)
    for n, m in ((5000, 300), (200, 300)):
        A = rng.normal(size=(n, m))
        A[:, 5] = 2 * A[:, 4]  # rank deficient: the minimum-norm solution
        B = rng.normal(size=(n, 4))
        ref, *_ = np.linalg.lstsq(A, B, rcond=None)
        np.testing.assert_allclose(chunked_lstsq(A, B, block=700), ref, atol=1e-10)
