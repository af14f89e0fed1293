"""Reading a corpus's frames without fresh memory per block, and the build's one block of memory (issue 28, item 8).

The shape PCA's sample is read by vector reads straight into its rows (:func:`vsynth.io.rows.gather_rows`), the
projection reads into two reused buffers with the next block read ahead (:func:`vsynth.io.rows.row_blocks`), and
the build keeps the sample, then those buffers, then the distance tiles in one block of memory
(:class:`vsynth.memory.Arena`).  None of it may change a value: the tests compare to the bit.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from vsynth.io.rows import gather_rows, row_blocks
from vsynth.memory import Arena


@pytest.fixture
def mapped(tmp_path, rng):
    X = rng.normal(size=(500, 7, 3)).astype(np.float32)
    np.save(tmp_path / "frames.npy", X)
    return X, np.load(tmp_path / "frames.npy", mmap_mode="r")


IDX = {
    "evenly spread": np.linspace(0, 499, 280).round().astype(np.int64),
    "runs and long gaps": np.r_[0:5, 40:41, 42:60, 100, 102, 104, 300:310, 499],
    "every row": np.arange(500),
    "one row": np.array([250]),
    "none": np.zeros(0, np.int64),
}


@pytest.mark.parametrize("name", IDX)
@pytest.mark.parametrize("chunk_bytes", [1, 4096, 64 << 20])
def test_gather_rows_reads_the_chosen_rows_of_a_mapped_file(mapped, name, chunk_bytes):
    X, mm = mapped
    idx = IDX[name]
    out = gather_rows(mm, idx, chunk_bytes=chunk_bytes, max_skip=3)
    np.testing.assert_array_equal(out, X[idx])
    assert out.dtype == X.dtype and out.flags.c_contiguous and not isinstance(out, np.memmap)


def test_gather_rows_finishes_short_reads(mapped, monkeypatch):
    # the kernel may fill fewer bytes than asked: the rest must still be read, into the right places
    X, mm = mapped
    real = os.preadv

    def short(fd, buffers, offset):
        first = memoryview(buffers[0])
        return real(fd, [first[:max(1, min(len(first), 100))]] + list(buffers[1:1]), offset)

    monkeypatch.setattr(os, "preadv", short)
    idx = IDX["evenly spread"]
    np.testing.assert_array_equal(gather_rows(mm, idx, max_skip=2), X[idx])


def test_gather_rows_of_an_array_in_memory_and_into_a_given_array(mapped):
    X, _ = mapped
    idx = IDX["runs and long gaps"]
    out = np.empty((len(idx), 7, 3), np.float32)
    assert gather_rows(X, idx, out, chunk_bytes=100) is out
    np.testing.assert_array_equal(out, X[idx])
    with pytest.raises(ValueError, match="increasing"):
        gather_rows(X, idx[::-1])
    with pytest.raises(ValueError, match="cannot hold"):
        gather_rows(X, idx, np.empty((len(idx), 7, 3), np.float64))


@pytest.mark.parametrize("prefetch", [True, False])
@pytest.mark.parametrize("step", [1, 64, 499, 500, 4096])
def test_row_blocks_read_every_block_into_reused_buffers(mapped, prefetch, step):
    X, mm = mapped
    starts, buffers = [], set()
    for a, block in row_blocks(mm, step, prefetch=prefetch):
        np.testing.assert_array_equal(block, X[a:a + step])
        starts.append(a)
        buffers.add(block.__array_interface__["data"][0])
    assert starts == list(range(0, 500, step))
    assert len(buffers) <= (2 if prefetch else 1)


def test_row_blocks_take_their_buffers_from_an_arena_and_views_in_memory(mapped):
    X, mm = mapped
    arena = Arena(2 * 64 * 21 * 4 + 64)
    base = arena.array(1, np.uint8).__array_interface__["data"][0]
    for a, block in row_blocks(mm, 64, memory=arena):
        np.testing.assert_array_equal(block, X[a:a + 64])
        assert base <= block.__array_interface__["data"][0] < base + arena.nbytes
    for _, block in row_blocks(X, 64):
        assert np.shares_memory(block, X)


def test_an_arena_hands_out_aligned_arrays_one_after_the_other():
    arena = Arena(10_000)
    a = arena.array((10, 3), np.float32)
    b = arena.array(100, np.float64)
    assert a.shape == (10, 3) and b.shape == (100,) and a.flags.c_contiguous
    assert a.__array_interface__["data"][0] % 64 == 0 and b.__array_interface__["data"][0] % 64 == 0
    assert not np.shares_memory(a, b)
    with pytest.raises(MemoryError):
        arena.array(10_000, np.uint8)
    assert Arena.size_of(((10, 3), np.float32), (100, np.float64)) == 128 + 800
    assert arena.fits(((10, 3), np.float32), (100, np.float64)) and not arena.fits((10_001, np.uint8))
    arena.reset()
    assert np.shares_memory(arena.array(8, np.uint8), a)
    arena.release()
    assert arena.nbytes == 0 and not arena.fits((1, np.uint8))


def test_the_build_in_one_block_of_memory_equals_each_stage_on_its_own(small_corpus):
    """The sample in the arena, then the projection's buffers where the sample was, then the tiles: the same PCA,
    positions and manifold as the stages fitted one by one in memory of their own, to the bit."""
    from vsynth.model import BuildConfig, build
    from vsynth.model.build import fit_shape_pca
    from vsynth.stages.manifold import Manifold, StateScaling, velocities

    config = BuildConfig(n_states=40, n_components=30, n_dims=8, pca_max_fit_frames=small_corpus.n_frames // 3)
    model = build(small_corpus, config)
    pca = fit_shape_pca(small_corpus, config)  # reads its own sample, no arena
    np.testing.assert_array_equal(model.pca.components_, pca.components_)
    np.testing.assert_array_equal(model.pca.mean_, pca.mean_)
    positions = pca.transform(small_corpus.frames)
    np.testing.assert_array_equal(model.positions, positions)
    vel = velocities(positions, small_corpus.offsets)
    M = StateScaling().fit(positions, vel).transform(positions, vel)
    manifold = Manifold(config.n_dims, mode=config.manifold_mode, random_state=config.random_state).fit(M)
    np.testing.assert_array_equal(model.manifold.Y_, manifold.Y_)
    np.testing.assert_array_equal(model.manifold.fast_W_, manifold.fast_W_)
