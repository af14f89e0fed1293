"""A build's long passes check for a cancel between bounded chunks of work (issue 24, "Jobs").

No clock: the work between two :func:`vsynth.jobs.checkpoint` calls is counted.  The shape PCA's mean
and variance passes read at most ``CHUNK_VALUES`` values per chunk (a 24-sentence corpus used to go
through them in one 850 MB chunk: a 3 s wait for a cancel); its products at most ``CHUNK_WORK``
multiply-adds per chunk.
"""

from __future__ import annotations

import numpy as np
import pytest

import vsynth.io.rows as rows_mod
import vsynth.stages.pca as pca_mod
from vsynth.stages.pca import CHUNK_VALUES, CHUNK_WORK, ShapePCA


@pytest.mark.parametrize("mapped", [False, True], ids=["in-memory", "memory-mapped"])
def test_every_pca_pass_checks_between_bounded_chunks(monkeypatch, tmp_path, mapped):
    n, d, k = 1500, 4000, 20  # 6M values: several chunks per pass
    X = np.random.default_rng(0).normal(size=(n, d)).astype(np.float32)
    if mapped:  # the frames of a corpus on disk: blocks read into reused buffers, the next one ahead
        np.save(tmp_path / "frames.npy", X)
        X = np.load(tmp_path / "frames.npy", mmap_mode="r")
    chunks: list[list[int]] = [[]]  # values read between consecutive checkpoints
    phase = {"products": False}
    real_blocks, real_check, real_rpca = rows_mod.row_blocks, rows_mod.checkpoint, pca_mod.randomized_pca

    def row_blocks(arr, step, **kw):
        for a, block in real_blocks(arr, step, **kw):
            chunks[-1].append(block.size)
            yield a, block

    def checkpoint():
        chunks.append([])
        real_check()

    def rpca(*a, **kw):
        phase["products"] = True
        chunks.append(["products"])
        return real_rpca(*a, **kw)

    monkeypatch.setattr(pca_mod, "row_blocks", row_blocks)
    monkeypatch.setattr(rows_mod, "checkpoint", checkpoint)
    monkeypatch.setattr(pca_mod, "randomized_pca", rpca)
    ShapePCA(k, solver="randomized").fit(X)
    split = next(i for i, c in enumerate(chunks) if c == ["products"])
    passes, products = chunks[:split], chunks[split + 1:]
    # the mean and the variance passes: each chunk at most CHUNK_VALUES values, so several chunks each
    assert max(sum(c) for c in passes) <= CHUNK_VALUES
    assert sum(1 for c in passes if c) >= 2 * int(np.ceil(n * d / CHUNK_VALUES))
    # the products: at most CHUNK_WORK multiply-adds a chunk (rows x d x the product's width <= k + 10)
    width = k + 10
    assert max(sum(c) for c in products) * width <= CHUNK_WORK
    assert sum(sum(c) for c in passes) == 2 * n * d  # every value read, once per pass
