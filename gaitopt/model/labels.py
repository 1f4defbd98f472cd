"""Marker labels of the common gait protocols, mapped onto the shipped humanoid's placements.

Labs name the same anatomical landmark in many ways: ``LASI`` (Plug-in Gait), ``l asis``
(Helen Hayes / Davis), ``L_IAS`` (Qualisys / ISB), ``L.ASIS`` (OpenSim gait2392, Cleveland),
``LASIS`` (CAST / IOR), with a subject prefix (``Subject01:LASI``, ``s1_LASI``) or another
separator.  :func:`normalise` reduces a label to a key (lower case, no separators, no subject
prefix); :data:`ALIASES` maps ``(side, landmark key)`` to the label of a placement in
:mod:`gaitopt.model.markersets`; :func:`match_labels` maps a whole trial and says which protocol
its spelling is.

Only landmarks with one agreed anatomical position are aliased (ASIS, PSIS, sacrum, greater
trochanter, lateral/medial femoral epicondyle, fibula head, tibial tuberosity, malleoli,
calcaneus, metatarsal heads, C7, jugular notch, acromion...).  Technical markers (thigh and shank
wands, clusters ``RTH1``..., ``L_THIGH_2``) have no anatomical placement: they are placed from
the data (:mod:`gaitopt.kinematics.segments` and the calibration's rigid attachment).

Protocol vocabularies (keys after :func:`normalise` and the side letter are taken off):

=====================================  ==========================================================
``Plug-in Gait/CGM``                   asi psi sacr thi kne tib ank hee toe fhd bhd sho c7 t10 clav strn rbak; CGM2 kneem/knm, med/mmed, fmh smh vmh
``Helen Hayes/Davis``                  asis sacrum/sacral thigh knee/knee1 shank/tibia mall/malleolus/ankle heel met/toe should/shoulder c7
``CAST/IOR``                           asis psis gt le me hf/fh tt lm mm ca fm/m1 sm/m2 vm/m5 (Cappozzo 1995, Leardini 2007)
``Qualisys/ISB``                       ias ips ftc fle fme fax ttc fal tam fcc fm1 fm2 fm5 sxs cv7 (Van Sint Jan 2007)
``OpenSim gait2392/Cleveland``         asis vsacral kneelat kneemed anklelat anklemed heel toetip thigh* shank* (gait2392_Scale_MarkerSet)
``OpenSim Rajagopal/Hamner``           asi psi lfc mfc lmal mmal cal toe mt5 acr clav c7 hjc kjc ajc; Hamner knee kneemedial ankle anklemedial heel mt5
=====================================  ==========================================================
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Sequence

from gaitopt.model import markersets

__all__ = ["normalise", "split_side", "ALIASES", "PROTOCOLS", "LabelMatch", "match_labels"]

_SEP = re.compile(r"[\s._\-:;,/|]+")
_UNLABELLED = re.compile(r"^\*\d+$|^(c3d)?unlabel", re.I)


def normalise(label: str) -> str:
    """The comparison key of a marker label: no subject prefix, lower case, no separators.

    ``"Subject01:LASI"``, ``"L.ASIS"``, ``"l asis"``, ``"L_ASIS"`` and ``"LASIS"`` give ``"lasi"``,
    ``"lasis"``, ``"lasis"``, ``"lasis"``, ``"lasis"``.  A subject prefix is what precedes the
    last ``:`` (Vicon Nexus writes ``Subject:LABEL``); prefixes such as ``s1_`` are removed by
    :func:`match_labels`, which tries the label without its leading tokens when the whole label
    is unknown.

    Parameters
    ----------
    label : str

    Returns
    -------
    str
    """
    s = str(label).strip()
    if ":" in s.rstrip(":"):
        s = s.rstrip(":").rsplit(":", 1)[1]
    return _SEP.sub("", s).lower()


def _tokens(label: str) -> list:
    s = str(label).strip()
    if ":" in s.rstrip(":"):
        s = s.rstrip(":").rsplit(":", 1)[1]
    # camelCase / letter-digit boundaries are not token boundaries (RTH1, LFAsuperior stay whole)
    return [t for t in _SEP.split(s) if t]


_SIDE_WORDS = (("left", "l"), ("right", "r"), ("l", "l"), ("r", "r"))


def split_side(label: str) -> list:
    """The ``(side, key)`` readings of a label: side ``"l"``, ``"r"`` or ``""`` (central).

    The side is a leading ``L``/``R``/``left``/``right`` (``LASI``, ``l asis``, ``Right.Knee``) or a
    trailing one written as a separate token (``ASIS_L``, ``knee right``).  Every reading is
    returned, the unsided one last, since ``LASI`` could also be a central label ``lasi``.

    Parameters
    ----------
    label : str

    Returns
    -------
    list of (str, str)
    """
    toks = [t.lower() for t in _tokens(label)]
    key = "".join(toks)
    out = []
    if len(toks) >= 2:
        if toks[-1] in ("l", "r", "left", "right"):
            out.append((toks[-1][0], "".join(toks[:-1])))
        if toks[0] in ("l", "r", "left", "right"):
            out.append((toks[0][0], "".join(toks[1:])))
    for word, side in _SIDE_WORDS:
        if key.startswith(word) and len(key) > len(word):
            out.append((side, key[len(word):]))
    out.append(("", key))
    return list(dict.fromkeys(out))


# (landmark keys, right-side target label with {S} for the side letter, protocols)
_PIG = "Plug-in Gait/CGM"
_HH = "Helen Hayes/Davis"
_CAST = "CAST/IOR"
_ISB = "Qualisys/ISB"
_G23 = "OpenSim gait2392/Cleveland"
_RAJ = "OpenSim Rajagopal/Hamner"

PROTOCOLS = (_PIG, _HH, _CAST, _ISB, _G23, _RAJ)
"""Protocol names :func:`match_labels` can report."""

_SIDED = (
    # pelvis
    (("asi",), "{S}ASI", (_PIG, _RAJ)),
    (("asis",), "{S}ASI", (_HH, _CAST, _G23, _RAJ)),
    (("ias",), "{S}_IAS", (_ISB,)),
    (("psi",), "{S}PSI", (_PIG, _RAJ)),
    (("psis",), "{S}PSI", (_CAST, _G23, _RAJ)),
    (("ips",), "{S}_IPS", (_ISB,)),
    # thigh / knee
    (("gt", "troch", "trochanter", "gtr"), "{S}_FTC", (_CAST,)),
    (("ftc",), "{S}_FTC", (_ISB,)),
    (("thi",), "{S}THI", (_PIG,)),
    (("thigh", "thighwand"), "{S}THI", (_HH,)),
    (("kne",), "{S}KNE", (_PIG,)),
    (("knee", "knee1", "kneelat", "latknee", "kneelateral"), "{S}KNE", (_HH, _G23, _RAJ)),
    (("le", "lfe", "lfc", "latepicondyle"), "{S}KNE", (_CAST, _RAJ)),
    (("fle",), "{S}_FLE", (_ISB,)),
    (("kneem", "knm", "kneemed", "kneemedial", "medknee", "me", "mfe", "mfc"), "{S}_FME", (_PIG, _G23, _RAJ, _CAST)),
    (("fme",), "{S}_FME", (_ISB,)),
    # shank / ankle
    (("hf", "fh", "fibhead", "fibula"), "{S}_FAX", (_CAST,)),
    (("fax",), "{S}_FAX", (_ISB,)),
    (("tt", "tibtub"), "{S}_TTC", (_CAST,)),
    (("ttc",), "{S}_TTC", (_ISB,)),
    (("tib",), "{S}TIB", (_PIG,)),
    (("shank", "tibia", "tibwand", "shankwand"), "{S}TIB", (_HH,)),
    (("ank",), "{S}ANK", (_PIG,)),
    (("ankle", "mall", "malleolus", "latmall", "anklelat", "lmal", "lm", "lmall"), "{S}ANK", (_HH, _G23, _RAJ, _CAST)),
    (("fal",), "{S}_FAL", (_ISB,)),
    (("med", "mmed", "mmal", "mm", "mmall", "medmall", "anklemed", "anklemedial"), "{S}_TAM", (_PIG, _RAJ, _CAST, _G23)),
    (("tam",), "{S}_TAM", (_ISB,)),
    # foot
    (("hee",), "{S}HEE", (_PIG,)),
    (("heel", "cal", "ca", "calc"), "{S}HEE", (_HH, _RAJ, _CAST, _G23)),
    (("fcc",), "{S}_FCC", (_ISB,)),
    (("toe",), "{S}TOE", (_PIG, _HH, _RAJ)),
    (("met", "meta", "met2", "mt2", "smh", "sm", "m2", "2mt"), "{S}TOE", (_HH, _PIG, _CAST, _RAJ)),
    (("fm2",), "{S}_FM2", (_ISB,)),
    (("fmh", "fm", "m1", "mt1", "met1", "1mt"), "{S}_FM1", (_PIG, _CAST, _RAJ)),
    (("fm1",), "{S}_FM1", (_ISB,)),
    (("vmh", "vm", "m5", "mt5", "met5", "5mt", "5thmt"), "{S}_FM5", (_PIG, _CAST, _RAJ)),
    (("fm5",), "{S}_FM5", (_ISB,)),
    # head / trunk
    (("fhd",), "{S}FHD", (_PIG,)),
    (("bhd",), "{S}BHD", (_PIG,)),
    (("sho",), "{S}SHO", (_PIG,)),
    (("should", "shoulder", "acr", "acromion", "acromium", "sae", "ac"), "{S}SHO", (_HH, _RAJ, _G23, _CAST)),
    # joint centres (virtual markers)
    (("hjc", "hip"), "{S}HJC", (_RAJ, _PIG, _HH)),
    (("kjc",), "{S}KJC", (_RAJ, _PIG)),
    (("ajc",), "{S}AJC", (_RAJ, _PIG)),
)

_CENTRAL = (
    (("sacr",), "SACR", (_PIG,)),
    (("sacrum", "sacral", "vsacral", "sac", "vsac"), "SACR", (_HH, _G23, _CAST)),
    (("c7",), "C7", (_PIG, _HH, _RAJ, _CAST)),
    (("cv7",), "CV7", (_ISB,)),
    (("t10",), "T10", (_PIG,)),
    (("clav", "ij", "jugular", "incisura"), "CLAV", (_PIG, _RAJ, _CAST)),
    (("sxs",), "SXS", (_ISB,)),
    (("strn", "px", "xiphoid"), "STRN", (_PIG, _CAST)),
    (("sternum",), "Sternum", (_G23,)),
    (("rbak",), "RBAK", (_PIG,)),
    (("tophead",), "Top.Head", (_G23,)),
)


def _build():
    table: dict = {}
    for keys, target, prots in _SIDED:
        for side in ("l", "r"):
            for k in keys:
                table.setdefault((side, k), (target.format(S=side.upper()), prots))
    for keys, target, prots in _CENTRAL:
        for k in keys:
            table.setdefault(("", k), (target, prots))
    return table


ALIASES = _build()
"""``(side, landmark key) -> (target placement label, protocols)``; side ``"l"``, ``"r"`` or ``""``."""


@dataclass(frozen=True)
class LabelMatch:
    """A trial's labels mapped onto the shipped placements.

    Attributes
    ----------
    mapping : dict
        Trial label -> label of a shipped placement (one trial label per placement).
    sets : tuple of str
        Shipped marker sets holding the targets (:data:`gaitopt.model.markersets.SET_NAMES`).
    protocol : str or None
        The protocol whose spelling matches most labels (one of :data:`PROTOCOLS`), None when
        nothing matched.
    protocol_counts : dict
        Protocol -> number of trial labels in its vocabulary.
    exact : tuple of str
        Trial labels that are shipped labels as they are.
    unmatched : tuple of str
        Trial labels mapped to nothing (technical markers, clusters, arms, model outputs).
    """

    mapping: dict
    sets: tuple
    protocol: str | None
    protocol_counts: dict = field(default_factory=dict)
    exact: tuple = ()
    unmatched: tuple = ()

    @property
    def renamed(self) -> dict:
        """Trial label -> target, only for labels that differ from their target."""
        return {k: v for k, v in self.mapping.items() if k != v}


def _lookup(label):
    """(target, protocols) of a label, trying it without leading tokens (subject prefixes)."""
    toks = _tokens(label)
    for start in range(len(toks)):
        cand = "_".join(toks[start:])
        for side, key in split_side(cand):
            hit = ALIASES.get((side, key))
            if hit is not None:
                return hit
        # a single-token label cannot lose a prefix
    return None


def match_labels(labels: Sequence[str]) -> LabelMatch:
    """Map a trial's marker labels onto the shipped humanoid's placements.

    A label that is a shipped label as it is keeps it (so Plug-in Gait, ISB, gait2392 files map
    exactly as before); any other label is looked up in :data:`ALIASES` after :func:`normalise`,
    also without leading tokens (``s1_LASI``, ``Subject01:LASI``) and with the side written as a
    prefix or a suffix.  When two labels reach one placement the exact one wins, then the first.

    Parameters
    ----------
    labels : sequence of str
        The trial's marker labels.

    Returns
    -------
    LabelMatch
    """
    set_of = {}
    for n in markersets.SET_NAMES:
        for m in markersets.marker_set(n):
            set_of.setdefault(m.name, n)
    labels = [str(x) for x in labels]
    mapping: dict = {}
    used: set = set()
    counts = {p: 0 for p in PROTOCOLS}
    exact = []
    for lab in labels:
        if lab in set_of and lab not in used:
            mapping[lab] = lab
            used.add(lab)
            exact.append(lab)
    for lab in labels:
        if lab in mapping or _UNLABELLED.match(lab):
            continue
        hit = _lookup(lab)
        if hit is None:
            continue
        target, prots = hit
        for p in prots:
            counts[p] += 1
        if target not in used and target in set_of:
            mapping[lab] = target
            used.add(target)
    # exact labels vote for the protocol of their spelling
    for lab in exact:
        hit = _lookup(lab)
        if hit is not None:
            for p in hit[1]:
                counts[p] += 1
        elif set_of[lab] == "gait2392":
            counts[_G23] += 1
        elif set_of[lab] == "isb":
            counts[_ISB] += 1
    best = max(PROTOCOLS, key=lambda p: counts[p]) if mapping else None
    sets = tuple(n for n in markersets.SET_NAMES if any(set_of[t] == n for t in mapping.values()))
    unmatched = tuple(lab for lab in labels if lab not in mapping)
    return LabelMatch(mapping=mapping, sets=sets, protocol=best, protocol_counts={p: c for p, c in counts.items() if c},
                      exact=tuple(exact), unmatched=unmatched)
