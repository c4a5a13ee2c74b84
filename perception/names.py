"""Which catalogue object the user asked for: exact names, aliases, a phrase that contains one, or a typo.

Open-vocabulary in the sense the catalogue allows: 'the red mug', 'Mugg' and 'soup can' all resolve; 'box' is
ambiguous (cracker_box, pudding_box) and the error lists the candidates; an unknown name lists the catalogue.
"""

from __future__ import annotations

import difflib
import re

from qdgrasp.errors import NotFoundError, PerceptionError
from qdgrasp.objects.catalogue import discover, lookup_key, name_index

STOP_WORDS = {"the", "a", "an", "this", "that", "my", "please", "pick", "grasp", "grab", "up", "of", "on", "table"}
TYPO_CUTOFF = 0.75  # difflib ratio for a typo to count as a match


class AmbiguousNameError(PerceptionError):
    """The name fits several catalogue objects; ``candidates`` lists them."""

    def __init__(self, text: str, candidates: list[str]):
        self.candidates = candidates
        super().__init__(f"'{text}' is ambiguous: it could be {', '.join(candidates)}; say which one")


def resolve_name(text: str) -> str:
    """The catalogue name meant by ``text``; AmbiguousNameError or NotFoundError (listing the catalogue) if none."""
    if not isinstance(text, str) or not text.strip():
        raise PerceptionError(f"expected an object name; found {text!r}")
    found = discover()
    index = name_index(found)
    key = lookup_key(text)
    if key in index:
        return index[key]
    words = [w for w in re.split(r"[^a-z0-9']+", text.lower()) if w and w not in STOP_WORDS]
    phrase = lookup_key(" ".join(words))
    if phrase in index:
        return index[phrase]
    # a phrase containing a name or alias ('the big red mug'), or a word that is part of several ('box')
    hits = _unique(index[k] for k in index if _contains(phrase, k))
    if not hits:
        hits = _unique(index[k] for k in index if any(w in k.split("_") for w in words))
    if not hits:
        hits = _unique(index[k] for k in difflib.get_close_matches(phrase, list(index), n=5, cutoff=TYPO_CUTOFF))
    if len(hits) == 1:
        return hits[0]
    if len(hits) > 1:
        raise AmbiguousNameError(text, sorted(hits))
    raise NotFoundError(f"no catalogue object is called '{text}'; catalogue: {', '.join(sorted(found))}")


def _contains(phrase: str, key: str) -> bool:
    return re.search(rf"(^|_){re.escape(key)}(_|$)", phrase) is not None


def _unique(names) -> list[str]:
    return list(dict.fromkeys(names))
