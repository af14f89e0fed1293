"""Articulatory model of the virtual speaker: phones -> articulator trajectories at the mesh rate.

Two stages, as in the coarticulation literature:

1. **Targets and dominance** (Cohen & Massaro): every phone instance has, for each articulator,
   a target value and a dominance that decays exponentially away from the phone centre.  The
   commanded articulator position is the dominance-weighted mean of all targets, so a weakly
   constrained articulator (lip rounding during /s/) takes its value from its neighbours
   (anticipatory and carry-over coarticulation) while a strongly constrained one (lip closure
   in /p/) keeps its own.  Diphthongs have two targets.
2. **Second-order dynamics**: each articulator follows its command as a damped mass-spring
   system, ``x'' = w^2 (u - x) - 2 zeta w x'``, integrated at 1 kHz.  Position and velocity are
   therefore coupled, short phones are undershot at fast rates, and the stiffness differs
   between opening and closing movements (closing is faster), so opening and closing differ.

Stressed vowels get larger movements, every instance gets random variation, and the sentence
gets a random effort level; all from one ``numpy.random.Generator``.

**Fast CV sequences (generator 4).**  Real speakers reach, or nearly reach, the vowel's opening on
every syllable of "sa sa sa" or "ma ma ma" at diadochokinetic rates (5-7 syllables/s, Fletcher 1972,
JSHR 15:763): the articulograph recording of issue 23 opens about 10-15 mm on every /a/ and closes on
every /s/.  Generator 3 opened -0.1 to 1.4 mm on such syllables, because consonants held the jaw and
lips far into the neighbouring vowels and slow dynamics lagged the phones.  What generator 4 relies on:

* *Undershoot comes from duration against the time constants of the movement* (Lindblom 1963, JASA
  35:1773: vowel undershoot grows as the vowel shortens), not from neighbouring phones holding an
  articulator they do not constrain.  The movement is a damped mass-spring whose peak velocity scales
  with its amplitude, as in lip and jaw kinematics of reiterated syllables (Kelso, Vatikiotis-Bateson,
  Saltzman & Kay 1985, JASA 77:266; the gestures of task dynamics, Saltzman & Munhall 1989, Ecol.
  Psychol. 1:333).  The jaw now opens at 7 Hz and closes at 9 Hz; the sentence-level speeds stay those
  of real speech (``tests/engine/test_speaker.py``: the MOCHA-TIMIT reference of
  :mod:`vsynth.speaker.kinematics`, closing faster than opening, jaw speed below 150 deg/s).
* *A movement is timed so that it, not its command, is centred on the phone*: each articulator's
  command leads the acoustic landmarks by its dynamics' low-frequency group delay (2 zeta / w, 25-60 ms),
  as articulatory movements precede their acoustic consequences.
* *Consonants constrain only the articulators they use.*  The jaw is raised by every obstruent, most
  by sibilants (the highest, least variable jaw position), then alveolar and bilabial stops, then
  velars (Keating, Lindblom, Lubker & Kreiman 1994, J. Phonetics 22:407; Mooshammer, Hoole & Geumann
  2007, Lang. Speech 50:145); a consonant's hold on the jaw and lips is narrow in time; bilabial contact
  is flat over the closure and gone just after it (a dominance exponent c = 4 in Cohen & Massaro's
  ``exp(-(|t| / w) ** c)``, 1993).
* *Aspirated stops release before the vowel*: English /p t k/ segments run to the voice onset, and the
  closure ends a voice-onset time (about 60 ms, Lisker & Abramson 1964, Word 20:384) earlier.

Measured on the virtual speaker's own stimuli (``vsynth.evaluation.syllables``, six voices): the mean
syllable contrast of the truth rose from 0.3 to 5.4 mm (bilabial syllables 9-11 mm, alveolar 4.5-6 mm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["PARAMETERS", "UNITS", "NEUTRAL", "articulate", "Articulation", "phone_targets", "is_vowel"]

PARAMETERS = ("jaw", "lip_open", "closure", "round", "spread", "tuck", "raise", "tongue")
UNITS = ("deg", "mm", "1", "1", "1", "1", "1", "1")
#                  jaw  lip  clo  rnd  spr  tuck rse  tongue
NEUTRAL = np.array([2.0, 1.0, 0.0, 0.1, 0.1, 0.0, 0.0, 0.0])
_RANGE = np.array([10.0, 7.0, 1.5, 1.0, 1.0, 1.0, 1.0, 1.0])

# natural frequency (Hz) for increasing and decreasing movements (jaw and lips: opening and closing; closure:
# contact and release); generator 3 had jaw 3.8 / 7.0, lip opening 2.4 / 6.0, closure 12 / 3.5
_F_UP = np.array([7.0, 4.0, 16.0, 5.5, 4.5, 7.0, 5.0, 7.0])
_F_DOWN = np.array([9.0, 10.0, 4.5, 4.5, 4.0, 6.0, 4.5, 6.0])
_ZETA = 0.8

# target (jaw deg, lip_open mm, closure, round, spread, tuck, raise); None = neutral value
_V = {
    "aa": (10.5, 1.22, 0, 0.10, 0.20, 0, 0.30), "ae": (9.5, 1.08, 0, 0.00, 0.50, 0, 0.40),
    "ah": (8.5, 0.98, 0, 0.05, 0.20, 0, 0.20), "ao": (8.5, 1.22, 0, 0.75, 0.00, 0, 0.10),
    "ax": (4.0, 0.73, 0, 0.10, 0.10, 0, 0.00), "eh": (7.0, 0.98, 0, 0.00, 0.45, 0, 0.20),
    "er": (4.8, 0.88, 0, 0.25, 0.10, 0, 0.10), "ih": (4.8, 0.88, 0, 0.00, 0.55, 0, 0.10),
    "iy": (3.2, 0.59, 0, 0.00, 0.95, 0, 0.10), "oh": (8.0, 1.22, 0, 0.60, 0.00, 0, 0.10),
    "uh": (4.0, 0.73, 0, 0.70, 0.00, 0, 0.00), "uw": (3.2, 0.49, 0, 1.00, 0.00, 0, 0.00),
}
_DIPHTHONGS = {"aw": ("aa", "uh"), "ay": ("aa", "ih"), "ey": ("eh", "ih"), "oy": ("ao", "ih"),
               "ow": ("ax", "uh"), "ia": ("ih", "ax"), "ea": ("eh", "ax"), "ua": ("uh", "ax")}
_C = {
    "p": (2.1, 0.0, 1.5, None, None, 0, None), "b": (2.1, 0.0, 1.5, None, None, 0, None),
    "m": (2.1, 0.0, 1.5, None, None, 0, None),
    "f": (2.1, 0.5, 0, None, 0.20, 1.0, 0.40), "v": (2.1, 0.5, 0, None, 0.20, 1.0, 0.40),
    "th": (3.1, 1.5, 0, None, 0.30, 0, 0.10), "dh": (3.1, 1.5, 0, None, 0.30, 0, 0.10),
    "t": (2.1, 1.0, 0, None, None, 0, None), "d": (2.1, 1.0, 0, None, None, 0, None),
    "n": (2.1, 1.0, 0, None, None, 0, None), "l": (2.8, 1.25, 0, None, None, 0, None),
    "s": (1.0, 0.75, 0, None, 0.35, 0, None), "z": (1.0, 0.75, 0, None, 0.35, 0, None),
    "sh": (1.4, 1.25, 0, 0.65, 0.00, 0, 0.50), "zh": (1.4, 1.25, 0, 0.65, 0.00, 0, 0.50),
    "ch": (1.4, 1.0, 0, 0.60, 0.00, 0, 0.45), "jh": (1.4, 1.0, 0, 0.60, 0.00, 0, 0.45),
    "k": (2.8, 1.25, 0, None, None, 0, None), "g": (2.8, 1.25, 0, None, None, 0, None),
    "ng": (2.8, 1.25, 0, None, None, 0, None), "hh": (None, None, 0, None, None, 0, None),
    "r": (2.8, 1.0, 0, 0.50, 0.00, 0, 0.20), "w": (2.1, 0.4, 0, 1.00, 0.00, 0, None),
    "y": (2.1, 0.75, 0, None, 0.70, 0, None), "sil": (1.4, 0.25, 0.8, 0.10, 0.10, 0, 0.00),
}
# tongue tip: up against (th, dh: between) the upper teeth
_TONGUE = {"th": 1.1, "dh": 1.1, "l": 0.9, "t": 0.8, "d": 0.8, "n": 0.8, "s": 0.3, "z": 0.3}
# dominance: how strongly a phone holds each articulator to its own target
_DOM_VOWEL = np.array([1.0, 1.0, 1.0, 0.6, 0.6, 1.0, 0.5, 0.6])
_DOM_CONS = np.array([0.3, 0.3, 0.5, 0.1, 0.12, 1.0, 0.3, 0.6])
_DOM_OVERRIDE = {
    ("p", 2): 10.0, ("b", 2): 10.0, ("m", 2): 10.0, ("p", 1): 2.0, ("b", 1): 2.0, ("m", 1): 2.0,
    ("f", 5): 12.0, ("v", 5): 12.0,
    ("sh", 3): 3.0, ("zh", 3): 3.0, ("ch", 3): 3.0, ("jh", 3): 3.0, ("w", 3): 6.0, ("r", 3): 1.5,
    ("th", 7): 4.0, ("dh", 7): 4.0, ("l", 7): 4.0, ("t", 7): 3.0, ("d", 7): 3.0, ("n", 7): 3.0,
    ("y", 4): 1.0, ("sil", 0): 0.4, ("sil", 1): 0.4, ("sil", 2): 0.6, ("hh", 0): 0.02, ("hh", 1): 0.02,
    # the jaw: every obstruent raises it, sibilants most (the highest, least variable jaw position), then
    # alveolar and bilabial stops and velars (Keating et al. 1994; Mooshammer et al. 2007)
    ("s", 0): 3.0, ("z", 0): 3.0, ("sh", 0): 2.0, ("zh", 0): 2.0, ("ch", 0): 2.0, ("jh", 0): 2.0,
    ("t", 0): 2.5, ("d", 0): 2.5, ("n", 0): 2.0, ("th", 0): 1.5, ("dh", 0): 1.5, ("l", 0): 1.0,
    ("f", 0): 1.5, ("v", 0): 1.5, ("p", 0): 2.5, ("b", 0): 2.5, ("m", 0): 2.5,
    ("k", 0): 2.0, ("g", 0): 2.0, ("ng", 0): 1.5,
}
# dominance decay width (s) = _WIDTH_A * duration + _WIDTH_B; rounding is anticipated further ahead
_WIDTH_A = np.array([0.45, 0.45, 0.50, 0.60, 0.55, 0.30, 0.45, 0.25])
_WIDTH_B = np.array([0.030, 0.030, 0.000, 0.070, 0.050, 0.015, 0.030, 0.015])
# the aperture articulators (jaw, lip opening) are asymmetric in time: a consonant's hold is
# anticipated late and released slowly, a vowel's opening is anticipated early and left quickly,
# so closing movements are faster than opening ones, as in articulograph recordings
_ASYM = np.array([0.3, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
# a consonant holds the jaw and the lips only around its own constriction: its dominance on them is this
# much narrower in time than a vowel's
_WIDTH_CONS = np.array([0.7, 0.7, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
_STRESS_GAIN = {0: 0.8, 1: 1.2, 2: 1.05}
# English voiceless stops are aspirated: the segment runs to the vowel's voice onset, the closure ends a
# voice-onset time earlier (about 60 ms for /p t k/, Lisker & Abramson 1964), at most this share of it
_ASPIRATED = ("p", "t", "k")
_VOT_S = 0.055
_VOT_SHARE = 0.4
# exponent c of the dominance function exp(-(|t| / width) ** c) (Cohen & Massaro 1993): bilabial contact is
# flat over the closure and gone soon after it (c = 2), the rest falls off exponentially (c = 1)
_SHAPE = np.array([1.0, 1.0, 4.0, 1.0, 1.0, 1.0, 1.0, 1.0])


def phone_targets(phone: str) -> list[np.ndarray]:
    """Target vectors of ``phone`` (two for a diphthong), missing entries set to neutral."""
    if phone in _DIPHTHONGS:
        return [phone_targets(p)[0] for p in _DIPHTHONGS[phone]]
    row = _V.get(phone) or _C.get(phone)
    if row is None:
        raise KeyError(phone)
    vec = [NEUTRAL[i] if v is None else float(v) for i, v in enumerate(row)]
    return [np.array(vec + [_TONGUE.get(phone, 0.0)])]


def _dominance(phone: str) -> np.ndarray:
    dom = (_DOM_VOWEL if (phone in _V or phone in _DIPHTHONGS) else _DOM_CONS).copy()
    for (p, i), v in _DOM_OVERRIDE.items():
        if p == phone:
            dom[i] = v
    return dom


@dataclass(frozen=True)
class Articulation:
    """Articulator trajectories of one sentence.

    Attributes
    ----------
    values : np.ndarray [shape=(n_frames, 8)]
        ``PARAMETERS`` at each mesh frame (frame i at time i / fps).
    velocity : np.ndarray [shape=(n_frames, 8)]
        Their time derivatives, per second.
    command : np.ndarray [shape=(n_frames, 8)]
        The coarticulated command the dynamics follow.
    """

    values: np.ndarray
    velocity: np.ndarray
    command: np.ndarray


@numba.njit(cache=True, nogil=True)
def _integrate(command, dt, w_up, w_down, zeta, x0):  # pragma: no cover - compiled
    n, p = command.shape
    x = x0.copy()
    v = np.zeros(p)
    xs = np.empty((n, p))
    vs = np.empty((n, p))
    for t in range(n):
        for j in range(p):
            w = w_up[j] if command[t, j] > x[j] else w_down[j]
            a = w * w * (command[t, j] - x[j]) - 2.0 * zeta * w * v[j]
            v[j] += a * dt  # semi-implicit Euler: stable at this step size
            x[j] += v[j] * dt
            xs[t, j] = x[j]
            vs[t, j] = v[j]
    return xs, vs


def is_vowel(phone: str) -> bool:
    """Whether ``phone`` is a vowel (a syllable nucleus) for the articulatory model."""
    return phone in _V or phone in _DIPHTHONGS


def articulate(phones, starts, ends, stress, *, n_frames: int, fps: float, rng: np.random.Generator,
               variation: float = 1.0, rate_hz: float = 1000.0, gain: np.ndarray | None = None) -> Articulation:
    """Articulator trajectories for a timed phone sequence.

    Parameters
    ----------
    phones : sequence of str [shape=(p,)]
        Project phones.
    starts, ends : np.ndarray [shape=(p,)]
        Segment times in seconds.
    stress : np.ndarray [shape=(p,)], int
        0 unstressed, 1 primary, 2 secondary (vowels only).
    n_frames : int
        Output frames; frame i is at time ``i / fps``.
    fps : float
    rng : numpy.random.Generator
        Source of the per-instance and per-sentence variation.
    variation : float
        Scale of the random variation (0 = the canonical speaker).
    rate_hz : float
        Integration rate of the dynamics.
    gain : np.ndarray [shape=(p,)], optional
        Multiplies each vowel's jaw and lip opening (from the audio; see
        :func:`vsynth.speaker.prosody.articulation_gain`).  Default 1.
    """
    starts = np.asarray(starts, float)
    ends = np.asarray(ends, float)
    events_t, events_w, events_tau, events_dom = [], [], [], []
    effort = np.exp(rng.normal(0.0, 0.06 * variation))
    gains = np.ones(len(phones)) if gain is None else np.asarray(gain, float)
    for ph, s, e, st, g_audio in zip(phones, starts, ends, stress, gains):
        dur = max(e - s, 1e-3)
        if ph in _ASPIRATED:  # the constriction is the segment's first part: it releases a VOT before its end
            dur = max(dur - min(_VOT_S, _VOT_SHARE * dur), 1e-3)
        targets = phone_targets(ph)
        dom = _dominance(ph) * np.exp(rng.normal(0.0, 0.15 * variation, len(PARAMETERS)))
        centres = [0.5] if len(targets) == 1 else [0.3, 0.8]
        is_vowel = ph in _V or ph in _DIPHTHONGS
        gain = _STRESS_GAIN.get(int(st), 1.0) * g_audio if is_vowel else 1.0
        for tau, c in zip(targets, centres):
            tau = tau.copy()
            if is_vowel:
                tau[:2] = NEUTRAL[:2] + (tau[:2] - NEUTRAL[:2]) * gain * effort
            tau += rng.normal(0.0, 0.06 * variation, len(PARAMETERS)) * _RANGE * (tau != 0)
            tau[2:] = np.clip(tau[2:], 0.0, 1.6)
            events_t.append(s + c * dur + rng.normal(0.0, 0.004 * variation))
            width = (_WIDTH_A * dur / len(targets) + _WIDTH_B) * (1.0 if is_vowel else _WIDTH_CONS)
            lead = 1.0 + (_ASYM if is_vowel else -_ASYM)      # before the centre
            events_w.append(np.stack([width * lead, width * (2.0 - lead)]))
            events_tau.append(tau)
            events_dom.append(dom)
    # each articulator's command leads the acoustic landmarks by its dynamics' low-frequency group delay
    # (2 zeta / w), so the movement, not the command, is centred on the phone
    w_mean = np.pi * (_F_UP + _F_DOWN)
    ev_t = np.array(events_t)[:, None, None] - (2.0 * _ZETA / w_mean)[None, None, :]
    ev_wb = np.array(events_w)[:, None, 0, :]
    ev_wa = np.array(events_w)[:, None, 1, :]
    ev_tau = np.array(events_tau)[:, None, :]
    ev_dom = np.array(events_dom)[:, None, :]

    shape = _SHAPE[None, None, :]
    dt = 1.0 / rate_hz
    t_end = n_frames / fps
    n_hi = int(np.ceil(t_end * rate_hz)) + 2
    t_hi = np.arange(n_hi) * dt
    # command: dominance-weighted mean of targets, in time chunks to bound memory
    command = np.empty((n_hi, len(PARAMETERS)))
    for a in range(0, n_hi, 2048):
        tt = t_hi[a:a + 2048][None, :, None]
        dt_ev = tt - ev_t
        d = ev_dom * np.exp(-(np.abs(dt_ev) / np.where(dt_ev < 0, ev_wb, ev_wa)) ** shape)
        command[a:a + 2048] = (d * ev_tau).sum(0) / (d.sum(0) + 1e-12)
    x0 = command[0].copy()
    xs, vs = _integrate(command, dt, 2 * np.pi * _F_UP, 2 * np.pi * _F_DOWN, _ZETA, x0)
    idx = np.minimum(np.round(np.arange(n_frames) / fps * rate_hz).astype(np.int64), n_hi - 1)
    return Articulation(values=xs[idx], velocity=vs[idx], command=command[idx])
