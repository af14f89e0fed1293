"""The project's British English phone set, its classes, and the phone table.

Everything here is read from one table, ``resources/phones.tsv`` (see
``resources/README.md``): the 45 project phones with their kind, articulatory
place and visual class (viseme), and, per alphabet (IPA, ARPAbet, TIMIT, MRPA,
SAMPA, eSpeak NG), every label of that alphabet that maps to each phone.  Rows of
kind ``sequence`` map one label to several project phones (eSpeak ``@L`` is
``ax l``).

How a label of each alphabet is normalised before the table is consulted is in
:mod:`vsynth.alphabets`; mapping lists of labels (alphabet detection, ``--phone-map``
files, eSpeak NG phonemes) is in :mod:`vsynth.phone_maps`.
"""

from __future__ import annotations

import csv
import functools
import os
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from vsynth.alphabets import label_candidates, table_label
from vsynth.errors import LabelError, ParameterError

__all__ = ["PHONES", "CONSONANTS", "VOWELS", "SILENCE", "KINDS", "PhoneClass", "PhoneTable", "resource_path",
           "load_phone_table", "LabelWarning", "phone_class", "fallback_phone", "phone_counts_table"]

SILENCE = "sil"
"""The project's silence phone."""

CONSONANTS: tuple[str, ...] = (
    "p", "b", "m", "f", "v", "th", "dh", "t", "d", "s", "z", "n",
    "l", "r", "sh", "zh", "ch", "jh", "k", "g", "ng", "hh", "w", "y",
)
VOWELS: tuple[str, ...] = (
    "aa", "ae", "ah", "ao", "aw", "ax", "ay", "ea", "eh", "er",
    "ey", "ia", "ih", "iy", "oh", "ow", "oy", "ua", "uh", "uw",
)
PHONES: tuple[str, ...] = CONSONANTS + VOWELS + (SILENCE,)
"""The 45 project phones in table order: 24 consonants, 20 vowels, ``sil``."""

KINDS = ("consonant", "vowel", "silence")
"""Kinds of project phone (table rows may also be of kind ``sequence``)."""

_REQUIRED_COLUMNS = ("phone", "kind", "place", "viseme")
_SEQUENCE = "sequence"
_EMPTY_CELL = "-"



def resource_path(name: str) -> Path:
    """Return the path of a bundled resource file.

    Parameters
    ----------
    name : str
        File name inside the repository's ``resources/`` folder, e.g. ``"phones.tsv"``.

    Returns
    -------
    pathlib.Path
        ``<repository>/resources/<name>`` in a checkout (the file need not exist);
        :func:`vsynth._resources.resource_path` decides where it is when that helper
        is present (it also knows the installed-wheel location).
    """
    try:
        from vsynth.resources import resource_path as _located
    except ImportError:  # pragma: no cover - helper not there
        return Path(__file__).resolve().parent.parent / "resources" / name
    return Path(_located(name))


class PhoneClass(NamedTuple):
    """The classes of one project phone (see :func:`phone_class`)."""

    phone: str
    kind: str
    place: str
    viseme: str


@dataclass(frozen=True, eq=False)
class PhoneTable:
    """The phone table: project phones, their classes and the alphabet mappings.

    Build one with :func:`load_phone_table`.

    Attributes
    ----------
    phones : tuple of str
        Project phones in table order.
    alphabets : tuple of str
        Names of the mapping columns (``"ipa"``, ``"arpabet"``, ...), in table order.
    path : str or None
        The file the table was read from.
    """

    phones: tuple[str, ...]
    alphabets: tuple[str, ...]
    _classes: dict = field(repr=False)
    _maps: dict = field(repr=False)
    path: str | None = None

    # -- classes ---------------------------------------------------------
    def _info(self, phone: str) -> PhoneClass:
        try:
            return self._classes[phone]
        except (KeyError, TypeError):
            raise LabelError(
                f"{phone!r} is not a project phone; allowed: {' '.join(self.phones)}",
                path=self.path,
            ) from None

    def kind(self, phone: str) -> str:
        """Return ``"consonant"``, ``"vowel"`` or ``"silence"`` for a project phone."""
        return self._info(phone).kind

    def place(self, phone: str) -> str:
        """Return the articulatory place class of a project phone (e.g. ``"bilabial"``)."""
        return self._info(phone).place

    def viseme(self, phone: str) -> str:
        """Return the visual class of a project phone (e.g. ``"rounded"``)."""
        return self._info(phone).viseme

    def phone_class(self, phone: str) -> PhoneClass:
        """Return kind, place and viseme of a project phone as a :class:`PhoneClass`."""
        return self._info(phone)

    def index(self, phone: str) -> int:
        """Return the position of a project phone in :attr:`phones`."""
        self._info(phone)
        return self.phones.index(phone)

    def labels(self, alphabet: str) -> tuple[str, ...]:
        """Return every label of an alphabet the table knows, sorted.

        Parameters
        ----------
        alphabet : str
            ``"vsynth"`` or one of :attr:`alphabets`.
        """
        return tuple(sorted(self._column(alphabet)))

    def _column(self, alphabet: str) -> dict:
        try:
            return self._maps[alphabet]
        except (KeyError, TypeError):
            allowed = ", ".join(("vsynth",) + self.alphabets)
            raise LabelError(f"alphabet {alphabet!r} is not known; allowed: {allowed}") from None

    # -- lookup ----------------------------------------------------------
    def lookup(self, label: str, alphabet: str) -> tuple[str, ...]:
        """Map one label of an alphabet to project phones.

        Parameters
        ----------
        label : str
            The label, as written in the label file.
        alphabet : str
            ``"vsynth"`` or one of :attr:`alphabets` (not ``"auto"``).

        Returns
        -------
        tuple of str
            One project phone, or several for a sequence label, or ``()`` when
            the alphabet has no such label.
        """
        column = self._column(alphabet)
        if not isinstance(label, str):
            return ()
        text = label.strip()
        if not text:
            return (SILENCE,)
        for candidate in label_candidates(text, alphabet):
            hit = column.get(candidate)
            if hit is not None:
                return hit
        if alphabet == "espeak" and "ipa" in self._maps:
            # eSpeak NG's IPA output is IPA: what the espeak column lacks, the ipa column may have
            return self.lookup(text, "ipa")
        return ()


def _split_cell(cell: str) -> list[str]:
    cell = cell.strip()
    if not cell or cell == _EMPTY_CELL:
        return []
    return cell.split()


def _parse_table(path: Path) -> PhoneTable:
    spath = os.fspath(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise LabelError("phone table not found", path=spath) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise LabelError(f"cannot read the phone table ({exc})", path=spath) from None

    lines = text.splitlines()
    start = 0
    while start < len(lines) and (not lines[start].strip() or lines[start].lstrip().startswith("#")):
        start += 1
    if start == len(lines):
        raise LabelError("the phone table has no header row", path=spath)
    reader = csv.reader(lines[start:], delimiter="\t", quoting=csv.QUOTE_NONE)
    header = [h.strip() for h in next(reader)]
    missing = [c for c in _REQUIRED_COLUMNS if c not in header]
    if missing:
        raise LabelError(
            f"the phone table header lacks column(s) {', '.join(missing)}; "
            f"it must start with {', '.join(_REQUIRED_COLUMNS)}",
            path=spath, row=start + 1,
        )
    alphabets = tuple(h for h in header if h not in _REQUIRED_COLUMNS)
    if "vsynth" in alphabets or "auto" in alphabets:
        raise LabelError("the phone table may not have a column named 'vsynth' or 'auto'",
                         path=spath, row=start + 1)
    col = {h: i for i, h in enumerate(header)}

    phones: list[str] = []
    classes: dict[str, PhoneClass] = {}
    maps: dict[str, dict[str, tuple[str, ...]]] = {a: {} for a in alphabets}
    sequences: list[tuple[int, tuple[str, ...], list[str]]] = []
    for offset, cells in enumerate(reader):
        rowno = start + 2 + offset
        if not cells or all(not c.strip() for c in cells):
            continue
        if len(cells) != len(header):
            raise LabelError(f"expected {len(header)} tab-separated cells, found {len(cells)}",
                             path=spath, row=rowno)
        phone, kind = cells[col["phone"]].strip(), cells[col["kind"]].strip()
        if kind == _SEQUENCE:
            target = tuple(phone.split("+"))
            sequences.append((rowno, target, cells))
            continue
        if kind not in KINDS:
            raise LabelError(f"kind {kind!r} is not one of {', '.join(KINDS + (_SEQUENCE,))}",
                             path=spath, row=rowno)
        if phone in classes or not phone or "+" in phone:
            raise LabelError(f"phone {phone!r} is empty, repeated or contains '+'", path=spath, row=rowno)
        phones.append(phone)
        classes[phone] = PhoneClass(phone, kind, cells[col["place"]].strip(), cells[col["viseme"]].strip())
        for a in alphabets:
            for label in _split_cell(cells[col[a]]):
                _add(maps[a], label, (phone,), a, spath, rowno)
    for rowno, target, cells in sequences:
        bad = [p for p in target if p not in classes]
        if bad or len(target) < 2:
            raise LabelError(f"sequence {'+'.join(target)!r} must join two or more project phones; "
                             f"not phones: {', '.join(map(repr, bad))}", path=spath, row=rowno)
        for a in alphabets:
            for label in _split_cell(cells[col[a]]):
                _add(maps[a], label, target, a, spath, rowno)
    if not phones:
        raise LabelError("the phone table has no phones", path=spath)
    maps_all = {"vsynth": {p: (p,) for p in phones}, **maps}
    return PhoneTable(tuple(phones), alphabets, classes, maps_all, spath)


def _add(column: dict, label: str, target: tuple, alphabet: str, path: str, row: int) -> None:
    label = table_label(label, alphabet)
    old = column.get(label)
    if old is not None and old != target:
        raise LabelError(
            f"{alphabet} label {label!r} maps to both {'+'.join(old)} and {'+'.join(target)}",
            path=path, row=row,
        )
    column[label] = target


@functools.lru_cache(maxsize=1)
def _bundled_table() -> PhoneTable:
    table = _parse_table(resource_path("phones.tsv"))
    if table.phones != PHONES:
        raise LabelError(f"the bundled phone table lists {' '.join(table.phones)}, "
                         f"not the project phones {' '.join(PHONES)}", path=table.path)
    return table


def load_phone_table(path: str | os.PathLike | None = None) -> PhoneTable:
    """Read a phone table.

    Parameters
    ----------
    path : str or os.PathLike, optional
        A table in the format of ``resources/phones.tsv``.  ``None`` (the default)
        reads the bundled table once and returns the cached copy afterwards.

    Returns
    -------
    PhoneTable

    Raises
    ------
    LabelError
        The file is missing, malformed, or maps one label to two different phones.
    """
    if path is None:
        return _bundled_table()
    return _parse_table(Path(path))


def _table(table: PhoneTable | None) -> PhoneTable:
    return load_phone_table() if table is None else table


class LabelWarning(UserWarning):
    """A label was mapped through another alphabet than the file's (a slip); the line names the
    file, the row and the mapping."""


def phone_class(phone: str, *, table: PhoneTable | None = None) -> PhoneClass:
    """Return the kind, place and viseme of a project phone.

    Parameters
    ----------
    phone : str
        A project phone, e.g. ``"b"``.
    table : PhoneTable, optional
        The phone table; the bundled one by default.

    Returns
    -------
    PhoneClass
        ``(phone, kind, place, viseme)``, e.g. ``("b", "consonant", "bilabial", "bilabial")``.
    """
    return _table(table).phone_class(phone)


def fallback_phone(phone: str, available: Iterable[str], *, table: PhoneTable | None = None) -> str:
    """Return the closest phone to ``phone`` that is available.

    Candidates are ranked by tier, then by distance in table order, then by table
    order (so the answer is deterministic):

    0. ``phone`` itself;
    1. same viseme and same place;
    2. same viseme;
    3. same place;
    4. same kind;
    5. for ``sil`` only: a bilabial (closed lips, the rest position);
    6. any other available phone (``sil`` before others).

    Parameters
    ----------
    phone : str
        A project phone.
    available : iterable of str
        The project phones that can be used (e.g. those a model has data for).
    table : PhoneTable, optional
        The phone table; the bundled one by default.

    Returns
    -------
    str
        An element of ``available``.

    Raises
    ------
    LabelError
        ``phone`` or an element of ``available`` is not a project phone, or
        ``available`` is empty.
    """
    return _fallback(phone, frozenset(available), _table(table))


@functools.lru_cache(maxsize=4096)
def _fallback(phone: str, avail: frozenset, tab: PhoneTable) -> str:
    """:func:`fallback_phone`, remembered per (phone, available set, table): the one memo that unit
    selection, the phonetic prior and the live aligner share (a ``PhoneTable`` hashes by identity; the
    answer does not depend on the order of ``available``, since ranks are unique)."""
    want = tab.phone_class(phone)
    for p in avail:
        tab.phone_class(p)
    if not avail:
        raise LabelError(f"no phone is available to stand in for {phone!r}")
    if phone in avail:
        return phone
    here = tab.index(phone)

    def rank(p: str) -> tuple[int, int, int]:
        c = tab.phone_class(p)
        if c.viseme == want.viseme and c.place == want.place:
            tier = 1
        elif c.viseme == want.viseme:
            tier = 2
        elif c.place == want.place:
            tier = 3
        elif c.kind == want.kind:
            tier = 4
        elif want.kind == "silence" and c.viseme == "bilabial":
            tier = 5
        elif c.kind == "silence":
            tier = 6
        else:
            tier = 7
        i = tab.index(p)
        return tier, abs(i - here), i

    return min(avail, key=rank)


def phone_counts_table(labels: Iterable[str], *, columns: int = 4, table: PhoneTable | None = None) -> str:
    """Format phone counts as a text table: consonants, then vowels, then silence.

    Parameters
    ----------
    labels : iterable of str
        Project phones (e.g. every segment label of a corpus).
    columns : int, default 4
        Number of ``phone count`` pairs per line.
    table : PhoneTable, optional
        The phone table; the bundled one by default.

    Returns
    -------
    str
        Every project phone with its count (zero included), in table order, under
        the headings ``Consonants``, ``Vowels`` and ``Silence``, then a total line.

    Raises
    ------
    LabelError
        A label is not a project phone (all such labels are listed).
    """
    tab = _table(table)
    counts = Counter(labels)
    bad = [lab for lab in counts if lab not in tab.phones]
    if bad:
        raise LabelError(
            f"not project phones: {', '.join(map(repr, bad))}; allowed: {' '.join(tab.phones)}"
        )
    if isinstance(columns, bool) or not isinstance(columns, int) or columns < 1:
        raise ParameterError(f"columns must be at least 1, got {columns!r}")
    width_p = max(len(p) for p in tab.phones)
    width_n = max(len(str(n)) for n in list(counts.values()) + [0])
    lines: list[str] = []
    for heading, kind in (("Consonants", "consonant"), ("Vowels", "vowel"), ("Silence", "silence")):
        group = [p for p in tab.phones if tab.kind(p) == kind]
        if not group:
            continue
        lines.append(f"{heading} ({sum(counts[p] for p in group)})")
        for i in range(0, len(group), columns):
            cells = [f"{p:<{width_p}} {counts[p]:>{width_n}}" for p in group[i:i + columns]]
            lines.append("   ".join(cells).rstrip())
    lines.append(f"Total {sum(counts.values())}")
    return "\n".join(lines) + "\n"
