"""Every synthesis setting (:class:`SynthesisConfig`), one field per lever.

Each field carries its own description in ``metadata``: the help text, the allowed values or range,
the command-line flag and whether the studio's synthesis dialog shows it.  The command line
(:func:`vsynth.cli.common.add_config_options`), the dialog and the validation are generated from it,
so a new lever is one field here and the stage function that reads it.
"""

from __future__ import annotations

from dataclasses import MISSING, asdict, dataclass, field, fields

from vsynth.errors import ParameterError

__all__ = ["SynthesisConfig", "Lever", "levers", "MIN_TEMPERATURE"]

MIN_TEMPERATURE = 0.05
"""The smallest state-posterior temperature but 0: below it the scaled forward pass
(:func:`vsynth.stages.viterbi.state_posteriors`) can lose the best path to underflow (a prefix more than about
745 x temperature median costs behind)."""


def lever(default, help: str, *, range=None, choices=None, flag=None, dialog: bool = True, odd: bool = False):
    """A :class:`SynthesisConfig` field with its description (see :class:`Lever`)."""
    return field(default=default, metadata={"help": help, "range": range, "choices": choices, "flag": flag,
                                            "dialog": dialog, "odd": odd})


@dataclass(frozen=True)
class Lever:
    """What the command line, the dialog and the checks know of one :class:`SynthesisConfig` field."""

    name: str
    type: type
    default: object
    help: str
    range: tuple | None
    choices: tuple | None
    flag: str
    dialog: bool
    odd: bool


@dataclass(frozen=True)
class SynthesisConfig:
    """Synthesis settings; each field's ``help`` (below, and ``vsynth synth --help``) says what it does.

    :meth:`paper` is the original method's configuration.  The defaults beyond the paper (context
    cost, closure guard, aligned relevant examples, contact) were chosen on held-back *training*
    texts (``scripts/choose_synthesis.py``, docs/evaluation.md), never on the test sentences; K, the
    prior's weight, the state posteriors and the articulation gain were chosen again together
    (``scripts/choose_posterior.py``), and the contact's share of each segment on the same split
    (``scripts/sweep_levers.py``); the posteriors' transitions and both temperatures in s13
    (``sweep_levers.py``, ``choose_live.py``), with the suite's behaviour tests as gates.
    """

    n_units: int = lever(6, "K, the best-ranked units per target phone whose frames are relevant examples",
                         range=(1, 1000), flag="--units")
    live_units: int = lever(30, "live mode: the units per target phone, ranked by their phonetic context (the "
                                "neighbours known so far) and duration, whose frames are relevant examples (0: every "
                                "unit of the phone)", range=(0, 100_000), dialog=False)
    window: int = lever(5, "frames of the Gaussian-weighted window of eq. 2 (odd)", range=(1, 99), odd=True)
    window_sigma: float = lever(1.0, "standard deviation of that window (frames)", range=(0.01, 100))
    repair: bool = lever(True, "add next-ranked units where the state path breaks (else lift the transition "
                               "constraint there, recorded as 'relaxed')")
    max_repairs: int = lever(200, "repair rounds before the last resort (lifting the transition constraint at "
                                  "the break)", range=(0, 100_000), dialog=False)
    coupled_dims: int = lever(30, "leading shape dimensions solved with their full joint covariance in MLPG",
                              range=(1, 1000), dialog=False)
    selection: str = lever("dtw", "rank units by DTW on the acoustic features (the method) or by duration "
                                  "similarity alone (an ablation)", choices=("dtw", "duration"))
    relevance: str = lever("aligned", "relevant examples: 'aligned' - the frames of the selected units that "
                                      "their DTW alignment maps to the target frame (beyond the paper); 'units' - "
                                      "every frame of the selected units (the paper); 'all' - every corpus frame "
                                      "(the global state-model baseline)", choices=("aligned", "units", "all"))
    align_tolerance: int = lever(4, "frames either side of the DTW-aligned example frames that also count",
                                 range=(0, 50))
    exclude_sentences: tuple = lever((), "corpus sentences whose units may not be used (leave-one-out)",
                                     dialog=False)
    contact: bool = lever(True, "contact-aware MLPG: drive the central inner-lip gaps to the corpus's own "
                                "contact gaps at p, b, m (and f, v) - beyond the paper")
    contact_labiodental: bool = lever(True, "also constrain f and v (the labiodental tuck), not only p, b, m")
    contact_sd_mm: float = lever(0.1, "standard deviation of the contact constraint (mm): smaller is stiffer",
                                 range=(0.001, 100))
    contact_fraction: float = lever(1.0, "central share of each contact phone's segment that is constrained (1: "
                                         "the whole segment)", range=(0.0, 1.0))
    context_weight: float = lever(0.5, "weight of the phonetic-context target cost in the unit ranking (0: DTW "
                                       "alone, as in the paper)", range=(0.0, 100.0))
    context_width: int = lever(1, "neighbours on each side that the context cost compares", choices=(1, 2))
    closure_guard: bool = lever(True, "keep the state path out of closed-lip states farther than closure_margin "
                                      "frames from every phone that closes the lips (beyond the paper)")
    closure_margin: int = lever(3, "frames either side of a closing phone where closed states stay allowed",
                                range=(0, 100))
    prior_weight: float = lever(0.5, "weight of the phonetic prior (viseme interpolation) in S^d where the front "
                                     "end's confidence in the audio is low (0: acoustic evidence alone, as in the "
                                     "paper; needs the articulatory front end)", range=(0.0, 100.0))
    posterior_temperature: float = lever(0.5, "MLPG on each frame's state posteriors (forward-backward over S^d and "
                                              "T at this temperature, in units of the median S^d) instead of the "
                                              "single best path (0: the best path, as in the paper; else at least "
                                              f"{MIN_TEMPERATURE}; live mode: live_posterior_temperature)",
                                         range=(0.0, 100.0))
    live_posterior_temperature: float = lever(0.6, "live mode: the temperature of the fixed-lag state posteriors "
                                                   "that MLPG blends, as posterior_temperature offline (0: the "
                                                   "decided states alone); chosen apart, since the fixed-lag "
                                                   "smoother sees only its lag ahead", range=(0.0, 100.0))
    transitions: str = lever("frequencies", "how the state posteriors weigh T's steps: 'frequencies' - each "
                                            "state's observed steps in the corpus, smoothed (an HMM); 'binary' - "
                                            "every allowed step 1, as T in eq. 3", choices=("frequencies", "binary"))
    transition_smoothing: float = lever(20.0, "pseudo-steps added to every step T allows before the frequencies "
                                              "are normalised (large: each allowed step of a state equally likely)",
                                        range=(0.0, 1e6))
    articulation_gain: float = lever(1.2, "MLPG's targets articulate this much further from the rest pose: each "
                                          "state mean's deviation from the corpus's mean shape at silences, and its "
                                          "velocity, times the gain (1: the state means, as in the paper)",
                                     range=(0.5, 3.0))

    @classmethod
    def paper(cls, **params) -> SynthesisConfig:
        """The original method's settings (K = 3, units ranked by DTW alone, every frame of the
        selected units relevant, no contact term, no closure guard, no phonetic prior); ``params``
        override fields."""
        return cls(**{"n_units": 3, "live_units": 0, "contact": False, "context_weight": 0.0, "closure_guard": False,
                      "relevance": "units", "prior_weight": 0.0, "posterior_temperature": 0.0,
                      "live_posterior_temperature": 0.0, "transitions": "binary",
                      "articulation_gain": 1.0, **params})

    @classmethod
    def from_dict(cls, d: dict) -> SynthesisConfig:
        """A config from :meth:`to_dict` (a result's ``meta["config"]``); unknown keys are an error."""
        d = dict(d)
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ParameterError(f"unknown synthesis setting(s): {', '.join(sorted(unknown))}")
        if "exclude_sentences" in d:
            d["exclude_sentences"] = tuple(int(x) for x in d["exclude_sentences"])
        return cls(**d)

    def to_dict(self) -> dict:
        return asdict(self)

    def __post_init__(self):
        for lv in levers():
            check_value(lv, getattr(self, lv.name))
        for name in ("posterior_temperature", "live_posterior_temperature"):
            if 0 < getattr(self, name) < MIN_TEMPERATURE:
                raise ParameterError(f"{name}={getattr(self, name)} must be 0 (the best path) or at least "
                                     f"{MIN_TEMPERATURE}")


def check_value(lv: Lever, value) -> None:
    """Raise :class:`ParameterError` quoting ``value`` and the allowed values when it is outside them."""
    if lv.choices is not None and value not in lv.choices:
        raise ParameterError(f"{lv.name}={value!r} is not one of {', '.join(str(c) for c in lv.choices)}")
    if lv.odd and (value < 1 or value % 2 == 0):
        raise ParameterError(f"{lv.name}={value} must be a positive odd number of frames")
    if lv.range is not None:
        lo, hi = lv.range
        if not lo <= value <= hi:
            raise ParameterError(f"{lv.name}={value} is outside the allowed range {lo:g}-{hi:g}")


_TYPES = {"int": int, "float": float, "bool": bool, "str": str, "tuple": tuple}


def levers() -> list[Lever]:
    """Every field of :class:`SynthesisConfig` with its description, in declaration order."""
    out = []
    for f in fields(SynthesisConfig):
        m = f.metadata
        default = f.default if f.default is not MISSING else f.default_factory()
        out.append(Lever(name=f.name, type=_TYPES[f.type] if isinstance(f.type, str) else f.type, default=default,
                         help=m["help"], range=m["range"], choices=m["choices"],
                         flag=m["flag"] or "--" + f.name.replace("_", "-"), dialog=m["dialog"], odd=m["odd"]))
    return out
