"""The result of a synthesis, with its trace: everything the app needs to show *why*.

Saved as one ``.npz`` of plain arrays plus a JSON header (no pickle).  A result on its own (``vsynth synth``)
holds everything (format version 1).  The rows of a batch share the model's shape basis (``k x 3V`` float32,
a third of a row's bytes): it is written once into the results' folder as ``basis-DIGEST.npy``
(:func:`share_basis`), named by its content, and each row's file names that file and its digest instead of
copying it (format version 2); :meth:`Result.load` reads it from beside the row and refuses, in one line, a row
whose basis file is missing or holds another basis.  A batch row goes one step further (format version 3): its
meshes are ``positions @ basis + basis_mean`` (:meth:`ShapePCA.inverse_transform`), so it stores the positions
only (about 0.2 MB instead of 8.6 MB of meshes for a 2.6 s sentence), and the meshes are computed where and
when they are first used (:attr:`Result.meshes`), with the same product on one BLAS thread as the synthesis,
so the same bits on the same machine and BLAS.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vsynth.errors import VSynthError
from vsynth.io.labels import Segments
from vsynth.io.npfiles import load_npz, save_npz
from vsynth.synthesis.basis import (
    SharedBasis,
    basis_digest,
    basis_extent,
    digest_of,
    meshes_of,
    share_basis,
    shared_basis_of,
    vertex_bound,
)
from vsynth.version import __version__

__all__ = ["Selection", "Repair", "Trace", "Result", "RESULT_FORMAT_VERSION", "SharedBasis", "share_basis",
           "basis_digest", "meshes_of"]

RESULT_FORMAT = "vsynth-result"
RESULT_FORMAT_VERSION = 1  # what a result holding its basis is written as (older vsynth reads it)
SHARED_BASIS_VERSION = 2  # a result naming a shared basis file beside it (vsynth before this refuses it in one line)
POSITIONS_ONLY_VERSION = 3  # ... and whose meshes are its positions through that basis, not stored
_READS = (RESULT_FORMAT_VERSION, SHARED_BASIS_VERSION, POSITIONS_ONLY_VERSION)
_SHARES = (SHARED_BASIS_VERSION, POSITIONS_ONLY_VERSION)


@dataclass
class Selection:
    """Unit selection for one target phone.

    Attributes
    ----------
    phone : str
        Target phone (as given).
    unit_phone : str
        Phone whose stored units were searched (differs when a fallback class was used).
    fallback : bool
    start, stop : int
        Target frames ``[start, stop)`` of the centre-to-centre segment.
    candidates : np.ndarray [shape=(c,)], int
        Unit indices (into the model's unit database), best first: all alternatives ranked.
    costs : np.ndarray [shape=(c,)]
        Their normalised DTW costs.
    n_used : int
        How many of the ranked candidates were used (K, plus any added by repair).
    forced : int or None
        A unit forced by the user for this segment (re-synthesis), else None.
    """

    phone: str
    unit_phone: str
    fallback: bool
    start: int
    stop: int
    candidates: np.ndarray
    costs: np.ndarray
    n_used: int
    forced: int | None = None

    @property
    def used(self) -> np.ndarray:
        """Unit indices whose frames were relevant examples."""
        if self.forced is not None:
            return np.array([self.forced], dtype=np.int64)
        return self.candidates[: self.n_used]


@dataclass
class Repair:
    """One break of the state path and what fixed it.

    Attributes
    ----------
    frame : int
        First target frame with no finite accumulated distance.
    segments : list of int
        Target segments (phones) whose relevant examples were widened.
    added : int
        Units added in total.
    method : str
        ``"units"`` (next-ranked units, as in the paper) or ``"all-states"`` (last resort: every
        state allowed at that frame).
    """

    frame: int
    segments: list
    added: int
    method: str = "units"


@dataclass
class Trace:
    """Intermediate results of a synthesis.

    Attributes
    ----------
    selections : list of Selection
        One per target phone.
    Sd : np.ndarray [shape=(L, N)]
        State distance matrix (inf where a state has no relevant example).
    SD : np.ndarray [shape=(L, N)]
        Accumulated distance.
    state_path : np.ndarray [shape=(L,)], int
    repairs : list of Repair
    positions, velocities : np.ndarray [shape=(L, k)]
        Trajectory in shape-PCA coefficients (MLPG output and its frame difference).
    manifold : np.ndarray [shape=(L, n_dims)]
        The trajectory in manifold coordinates.
    mfcc : np.ndarray [shape=(L, n_features)]
        Normalised target MFCCs.
    timings : dict
        Seconds per stage.
    contact : np.ndarray [shape=(L,)], int8
        Frames the contact term of MLPG acted on: 0 none, 1 bilabial (p, b, m),
        2 labiodental (f, v); all 0 when contact was off.
    guarded : np.ndarray [shape=(L,)], bool
        Frames where the closure guard kept the path out of closed-lip states
        (``SynthesisConfig.closure_guard``); all False when it was off.
    confidence : np.ndarray [shape=(L,)], float32
        The weight of the acoustic evidence against the phonetic prior in ``S^d``
        (:mod:`vsynth.synthesis.prior`); all 1 when there was no prior term.
    shed : np.ndarray [shape=(L,)], int8
        Live mode's shed level per frame (:mod:`vsynth.live.shed`: 0 full work, 1 not rendered, 2 coarse
        search, 3 decided without the search); all 0 offline.
    certainty : np.ndarray [shape=(L,)], float32
        The posterior of the state path's state at each frame, 0-1 (MLPG on the state posteriors,
        ``SynthesisConfig.posterior_temperature``): low where MLPG blends several states; all 1 when MLPG
        followed the path alone.  Given as None with ``posteriors``: read from them at the path.
    posteriors : np.ndarray [shape=(L, N)], float32, or None
        Every state's posterior at each frame (:func:`vsynth.stages.viterbi.state_posteriors`), dense, rows
        summing to 1, the small ones dropped: the states MLPG blends; ``certainty`` is its value at the path.
        None when MLPG followed the best path alone (``posterior_temperature`` 0, ``--paper``), in live mode
        and in results saved before it was kept.
    """

    selections: list
    Sd: np.ndarray
    SD: np.ndarray
    state_path: np.ndarray
    repairs: list
    positions: np.ndarray
    velocities: np.ndarray
    manifold: np.ndarray
    mfcc: np.ndarray
    timings: dict = field(default_factory=dict)
    contact: np.ndarray | None = None
    guarded: np.ndarray | None = None
    confidence: np.ndarray | None = None
    shed: np.ndarray | None = None
    certainty: np.ndarray | None = None
    posteriors: np.ndarray | None = None

    def __post_init__(self):
        if self.contact is None:
            self.contact = np.zeros(len(self.state_path), np.int8)
        self.contact = np.asarray(self.contact, np.int8)
        if self.guarded is None:
            self.guarded = np.zeros(len(self.state_path), bool)
        self.guarded = np.asarray(self.guarded, bool)
        if self.confidence is None:
            self.confidence = np.ones(len(self.state_path), np.float32)
        self.confidence = np.asarray(self.confidence, np.float32)
        self.shed = np.zeros(len(self.state_path), np.int8) if self.shed is None else np.asarray(self.shed, np.int8)
        if self.posteriors is not None:
            p = self.posteriors
            self.posteriors = np.asarray(p.toarray() if hasattr(p, "toarray") else p, np.float32)  # (scipy sparse)
            if self.certainty is None and self.posteriors.ndim == 2 and len(self.posteriors) == len(self.state_path):
                self.certainty = self.posteriors[np.arange(len(self.state_path)), np.asarray(self.state_path)]
        self.certainty = (np.ones(len(self.state_path), np.float32) if self.certainty is None
                          else np.asarray(self.certainty, np.float32))


@dataclass
class Result:
    """A synthesised utterance.

    Attributes
    ----------
    meshes : np.ndarray [shape=(L, V, 3)], float32
        Synthetic lower-face vertices per frame (``positions @ basis + basis_mean``).  Given as None, they are
        that product of ``trace.positions``, computed on first use (:func:`meshes_of`; a batch row of format 3
        and ``synthesis_job(..., meshes=False)``), and :attr:`meshes_derived` is True.
    faces : np.ndarray [shape=(F, 3)], int32
    fps : float
    audio : np.ndarray [shape=(n,)], float32
    sr : int
    segments : Segments
        The target phones (project phone set) in seconds.
    trace : Trace
    basis_mean : np.ndarray [shape=(V * 3,)]
    basis : np.ndarray [shape=(k, V * 3)]
        Shape PCA modes (morph targets for export).
    meta : dict
        Model path/fingerprint, config, input files, text.
    truth : np.ndarray [shape=(L, V, 3)] or None
        Ground-truth meshes when known (virtual speaker, training sentence).
    """

    meshes: np.ndarray | None
    faces: np.ndarray
    fps: float
    audio: np.ndarray
    sr: int
    segments: Segments
    trace: Trace
    basis_mean: np.ndarray
    basis: np.ndarray
    meta: dict = field(default_factory=dict)
    truth: np.ndarray | None = None

    @property
    def meshes_derived(self) -> bool:
        """Whether the meshes are ``trace.positions`` through the basis (given as None), so a row that shares
        the basis need not store them."""
        return self.__dict__.get("_derived", False)

    @property
    def n_frames(self) -> int:
        m = self.__dict__.get("_meshes")
        return len(self.trace.positions) if m is None else len(m)

    @property
    def duration(self) -> float:
        return self.n_frames / self.fps

    @property
    def phone_source(self) -> dict:
        """Where the target phones came from: ``{"kind": k, "detail": d}`` with ``k`` a key of
        :data:`vsynth.synthesis.phones.PHONE_SOURCES` (results saved before the field existed: read
        from their older keys)."""
        src = self.meta.get("phone_source")
        if isinstance(src, dict) and "kind" in src:
            return {"kind": str(src["kind"]), "detail": str(src.get("detail", ""))}
        if self.meta.get("recognised") or str(self.meta.get("phones", "")).startswith("recognised"):
            return {"kind": "recognised", "detail": ""}
        if self.meta.get("phones"):
            return {"kind": "labels", "detail": str(self.meta["phones"])}
        return {"kind": "given", "detail": ""}

    def summary(self) -> str:
        tr = self.trace
        sel = tr.selections
        n_fb = sum(s.fallback for s in sel)
        lines = [
            f"synthesised {self.n_frames} frames ({self.duration:.2f} s at {self.fps:g} fps), {len(sel)} phones",
            f"units       K={self.meta.get('config', {}).get('n_units', '?')} per phone; "
            f"{n_fb} phone(s) used a fallback class" + (
                " (" + ", ".join(f"{s.phone}->{s.unit_phone}" for s in sel if s.fallback) + ")" if n_fb else ""),
            f"states      path visits {len(np.unique(tr.state_path))} distinct states, "
            f"{int((np.diff(tr.state_path) != 0).sum())} changes",
            f"repairs     {len(tr.repairs)}" + ("" if not tr.repairs else " at frames " + ", ".join(
                str(r.frame) for r in tr.repairs)),
            f"phones      {self.phone_source['kind']}" + (f" ({self.phone_source['detail'][:60]})"
                                                          if self.phone_source["detail"] else ""),
        ]
        if tr.timings:
            total = sum(tr.timings.values())
            lines.append("timings     " + ", ".join(f"{k} {1000 * v:.0f} ms" for k, v in tr.timings.items())
                         + f"; total {1000 * total:.0f} ms = {self.duration / max(total, 1e-9):.0f}x real time")
        return "\n".join(lines)

    # ------------------------------------------------------------------ persistence
    def save(self, path, *, force: bool = True, basis: SharedBasis | None = None) -> Path:
        """Write ``.npz`` + JSON header atomically, to exactly ``path`` (the CLI applies :mod:`vsynth._paths`;
        ``force=False``: never replace a file that appeared there meanwhile).

        ``basis`` (from :func:`share_basis` on ``path``'s folder): the shape basis is not copied into the file,
        which names that basis file and its digest instead; it must hold this result's basis."""
        path = Path(path)
        _check_loaded(self, path, what="the result to write", basis_checked=basis is not None)
        tr = self.trace
        version = RESULT_FORMAT_VERSION
        if basis is not None:
            if digest_of(self.basis) != basis.digest:
                raise VSynthError(f"the result's shape basis is not the one shared as {basis.name}", path=path)
            if not (path.parent / basis.name).is_file():
                raise VSynthError(f"the shared shape basis {basis.name} is not in the result's folder", path=path)
            version = POSITIONS_ONLY_VERSION if self.meshes_derived else SHARED_BASIS_VERSION
        header = {
            "format": RESULT_FORMAT, "format_version": version, "vsynth_version": __version__,
            "fps": self.fps, "sr": self.sr, "meta": self.meta, "labels": list(self.segments.labels),
            "selections": [{"phone": s.phone, "unit_phone": s.unit_phone, "fallback": bool(s.fallback),
                            "start": int(s.start), "stop": int(s.stop), "n_used": int(s.n_used),
                            "forced": None if s.forced is None else int(s.forced)} for s in tr.selections],
            "repairs": [{"frame": int(r.frame), "segments": [int(x) for x in r.segments], "added": int(r.added),
                         "method": r.method} for r in tr.repairs],
            "timings": tr.timings,
        }
        if basis is not None:
            header["basis_file"] = {"name": basis.name, "digest": basis.digest}
        arrays = {"faces": self.faces,
                  "audio": self.audio, "seg_starts": self.segments.starts, "seg_ends": self.segments.ends,
                  "Sd": tr.Sd, "SD": tr.SD, "state_path": tr.state_path, "positions": tr.positions,
                  "velocities": tr.velocities, "manifold": tr.manifold, "mfcc": tr.mfcc, "contact": tr.contact,
                  "guarded": tr.guarded, "confidence": tr.confidence, "shed": tr.shed, "certainty": tr.certainty,
                  "basis_mean": self.basis_mean}
        if basis is None:
            arrays["basis"] = self.basis
        if version != POSITIONS_ONLY_VERSION:
            arrays["meshes"] = self.meshes  # (computed now when they were derived and never used)
        for i, s in enumerate(tr.selections):
            arrays[f"sel{i}_candidates"] = s.candidates
            arrays[f"sel{i}_costs"] = s.costs
        if self.truth is not None:
            arrays["truth"] = self.truth
        if tr.posteriors is not None:
            arrays["posteriors"] = tr.posteriors
        return save_npz(path, header, arrays, force=force)

    @classmethod
    def load(cls, path) -> Result:
        from vsynth.io.paths import input_file

        path = input_file(path, suffix=".npz")  # "out" finds out.npz (the rule of vsynth._paths)
        z, h = load_npz(path, fmt=RESULT_FORMAT, version=_READS, what="result")
        _check_header(h, path)
        shared = shared_basis_of(h, z, path) if h.get("format_version") in _SHARES else None
        try:
            sels = [Selection(candidates=z[f"sel{i}_candidates"], costs=z[f"sel{i}_costs"], **s)
                    for i, s in enumerate(h["selections"])]
            trace = Trace(selections=sels, Sd=z["Sd"], SD=z["SD"], state_path=z["state_path"],
                          repairs=[Repair(**r) for r in h["repairs"]], positions=z["positions"],
                          velocities=z["velocities"], manifold=z["manifold"], mfcc=z["mfcc"], timings=h["timings"],
                          contact=z["contact"] if "contact" in z.files else None,
                          guarded=z["guarded"] if "guarded" in z.files else None,
                          confidence=z["confidence"] if "confidence" in z.files else None,
                          shed=z["shed"] if "shed" in z.files else None,
                          certainty=z["certainty"] if "certainty" in z.files else None,
                          posteriors=z["posteriors"] if "posteriors" in z.files else None)
            segs = Segments(starts=z["seg_starts"], ends=z["seg_ends"], labels=tuple(h["labels"]))
            derived = h["format_version"] == POSITIONS_ONLY_VERSION
            if derived and "meshes" in z.files:
                raise VSynthError("a result of format 3 holds no meshes (they are its positions through the "
                                  "shared basis), yet this one has a 'meshes' member", path=path)
            result = cls(meshes=None if derived else z["meshes"], faces=z["faces"], fps=float(h["fps"]),
                         audio=z["audio"], sr=int(h["sr"]), segments=segs, trace=trace, basis_mean=z["basis_mean"],
                         basis=z["basis"] if shared is None else shared, meta=h["meta"],
                         truth=z["truth"] if "truth" in z.files else None)
        except VSynthError as exc:
            if exc.path is None:  # e.g. segments that disagree: still name the file
                raise VSynthError(exc.message, path=path, row=exc.row) from None
            raise
        except (KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError) as exc:
            raise VSynthError(f"the result file is incomplete or damaged ({str(exc)[:200]})", path=path) from None
        _check_loaded(result, path)
        return result


def _check_header(h: dict, path) -> None:
    """The JSON header's fields are of the types the result is rebuilt from."""
    types = {"meta": dict, "labels": list, "selections": list, "repairs": list, "timings": dict}
    for key, kind in types.items():
        if not isinstance(h.get(key), kind):
            raise VSynthError(f"the result header's {key!r} is {type(h.get(key)).__name__}, not "
                              f"{kind.__name__}", path=path)
    if not all(isinstance(x, str) for x in h["labels"]) or not all(isinstance(x, dict) for x in
                                                                    h["selections"] + h["repairs"]):
        raise VSynthError("the result header's labels, selections or repairs are malformed", path=path)


def _check_loaded(r: Result, path, *, what: str = "", basis_checked: bool = False) -> None:
    """Shapes, finiteness and index ranges of a loaded result (what export and the app rely on), and
    rates that agree with the lengths (the audio lasts as long as the meshes).  ``basis_checked``: the
    basis's values were checked once for all the rows that share it (its shape still is, every time)."""
    from vsynth.checks.validate import (
        LIMITS,
        bounded_float,
        bounded_int,
        check_finite,
        check_float_range,
        check_index,
        check_shapes,
    )

    pre = f"{what}: " if what else ""
    bounded_float(r.fps, f"{pre}the result's fps", lo=LIMITS["fps"][0], hi=LIMITS["fps"][1], path=path,
                  error=VSynthError)
    bounded_int(r.sr, f"{pre}the result's sr", lo=1, hi=LIMITS["sample_rate"][1], path=path, error=VSynthError)
    lazy = r.__dict__.get("_meshes") is None  # derived meshes not computed yet: checked through their bound
    arrays = {"faces": r.faces, "audio": r.audio, "basis_mean": r.basis_mean, "basis": r.basis,
              "positions": r.trace.positions, "state_path": r.trace.state_path}
    if not lazy:
        arrays["meshes"] = r.meshes
    dims = check_shapes(arrays, {"meshes": ("L", "V", 3), "faces": ("nf", 3), "audio": ("n",), "basis_mean": ("D",),
                                 "basis": ("k", "D"), "positions": ("L", "k"), "state_path": ("L",)}, path=path,
                        optional=("meshes",))
    if lazy:
        dims["V"] = dims["D"] // 3
    if dims["D"] != 3 * dims["V"] or dims["L"] < 1:
        raise VSynthError(f"member 'basis' has {dims['D']} columns; expected 3 x {dims['V']} vertices", path=path)
    for name in ("audio", "basis_mean", "positions") + (() if basis_checked else ("basis",)) + (
            () if lazy else ("meshes",)):
        check_finite(name, arrays[name], path=path)
    if not lazy or not _within(r.trace.positions, r.basis, r.basis_mean, 1e6):
        check_finite("meshes", r.meshes, path=path)
        check_float_range("meshes", r.meshes, -1e6, 1e6, path=path, what="vertex coordinates")
    check_index("faces", r.faces, dims["V"], path=path, what=f"the meshes have {dims['V']} vertices")
    check_index("state_path", r.trace.state_path, 2 ** 31, path=path)
    shed = r.trace.shed
    if shed.shape != (dims["L"],) or (len(shed) and not 0 <= int(shed.min()) <= int(shed.max()) <= 3):
        raise VSynthError(f"member 'shed' has shape {shed.shape} or levels outside 0-3; expected ({dims['L']},)",
                          path=path)
    _check_probabilities(r.trace, dims["L"], path)
    if not (np.isfinite(r.fps) and r.fps > 0) or not 1 <= r.sr <= 1_000_000:
        raise VSynthError(f"fps={r.fps} / sr={r.sr} are not a positive frame and sample rate", path=path)
    seconds, audio_s = dims["L"] / r.fps, dims["n"] / r.sr
    if dims["n"] and abs(audio_s - seconds) > 0.5 + 0.05 * seconds:
        raise VSynthError(f"{pre}its {dims['n']} audio samples at {r.sr} Hz last {audio_s:.3g} s but its "
                          f"{dims['L']} frames at {r.fps:g} fps last {seconds:.3g} s (a wrong sr or fps?)", path=path)


def _check_probabilities(tr: Trace, L: int, path) -> None:
    """The trace's path certainty [L] and state posteriors [L, N] (N: ``S^d``'s states) are finite, 0-1."""
    for name, value, shape, what in (("certainty", tr.certainty, (L,), "probabilities"),
                                     ("posteriors", tr.posteriors, (L, np.shape(tr.Sd)[-1]), "state probabilities")):
        if value is None:
            continue
        if value.shape != shape or not np.isfinite(value).all() or (value.size and not 0 <= float(value.min()) <=
                                                                    float(value.max()) <= 1.0 + 1e-6):
            raise VSynthError(f"member {name!r} has shape {value.shape} or values outside 0-1 (or not finite); "
                              f"expected {shape} {what}", path=path)


def _within(positions: np.ndarray, basis: np.ndarray, mean: np.ndarray, limit: float) -> bool:
    """Whether every vertex of ``positions @ basis + mean`` is surely within ``+-limit`` (:func:`vertex_bound`;
    finite inputs)."""
    return not len(positions) or bool(vertex_bound(positions, basis_extent(basis, mean)) <= limit)


def _get_meshes(self: Result) -> np.ndarray:
    m = self.__dict__.get("_meshes")
    if m is None:
        m = meshes_of(self.trace.positions, self.basis, self.basis_mean)
        self.__dict__["_meshes"] = m
    return m


def _set_meshes(self: Result, value) -> None:
    self.__dict__["_meshes"] = value
    self.__dict__["_derived"] = value is None


Result.meshes = property(_get_meshes, _set_meshes, doc="The meshes (see the class's attributes).")
