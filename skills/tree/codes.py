"""The failure-code registry: every reason code a behaviour may fail with, each with what it means.

A code is data the trees act on (``retry: {codes: [...]}``) and the executive reports, so a typo must not pass
silently: the tree loader rejects a ``retry.codes`` entry or a ``Fail`` code that is not registered, and
``Leaf.fail`` refuses one (a programming error). The framework's own codes are below; a skill registers its codes
through the entry-point group ``qdgrasp.failure_codes`` (``name = "package.module:CODES"``, a mapping of code to
description), or in code with ``register_codes``.
"""

from __future__ import annotations

import difflib
import importlib.metadata
import re
from collections.abc import Mapping

from qdgrasp.errors import ConfigError

ENTRY_POINT_GROUP = "qdgrasp.failure_codes"
_CODE = re.compile(r"[a-z][a-z0-9_]*")

FRAMEWORK: dict[str, str] = {
    "error": "an exception: a qdgrasp error's message verbatim, any other as 'Type: message'",
    "missing_input": "a required input reads a blackboard key that is not there",
    "bad_input": "an input's value has the wrong type or shape",
    "timeout": "a timeout decorator fired and halted its child (or the mission's task timeout)",
    "halted": "the behaviour was cancelled: a higher priority took over or the mission was halted",
    "guard": "a guard's condition stopped holding",
    "check_failed": "CheckBlackboard's test does not hold",
    "failed": "Fail's default: the tree gave up on purpose",
}

_codes: dict[str, str] = {}
_origins: dict[str, str] = {}
_installed: dict[str, str] = {}  # the framework's and the entry points' codes (not those registered at run time)
_loaded = False


def register_codes(codes: Mapping[str, str], origin: str = "") -> None:
    """Add ``{code: description}``; a code registered twice with another description is a conflict."""
    for code, description in codes.items():
        if not (isinstance(code, str) and _CODE.fullmatch(code)):
            raise ConfigError(f"failure code {code!r} from {origin or '?'}: expected lower_snake_case")
        if not (isinstance(description, str) and description.strip()):
            raise ConfigError(f"failure code '{code}' from {origin or '?'}: needs a description")
        if _codes.get(code, description) != description:
            raise ConfigError(
                f"failure code '{code}' is registered twice with different meanings: by {_origins[code]} "
                f"and by {origin or '?'}"
            )
        _codes[code] = description
        _origins.setdefault(code, origin or "?")


def _load() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    sources: list[tuple[Mapping[str, str], str]] = [(FRAMEWORK, __name__)]
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        codes = ep.load()
        if not isinstance(codes, Mapping):
            raise ConfigError(f"entry point '{ep.name}' ({ep.value}) of {ENTRY_POINT_GROUP}: expected a mapping")
        sources.append((codes, ep.value))
    for codes, origin in sources:
        register_codes(codes, origin)
        _installed.update(codes)


def registered() -> dict[str, str]:
    """Every registered code and its description, sorted by code."""
    _load()
    return dict(sorted(_codes.items()))


def installed() -> dict[str, str]:
    """The codes the framework and the installed skills' entry points register (what the docs list), sorted."""
    _load()
    return dict(sorted(_installed.items()))


def origin(code: str) -> str:
    """Who registered ``code``: a module or an entry point's ``module:attribute``."""
    _load()
    return _origins[code]


def is_registered(code: str) -> bool:
    _load()
    return code in _codes


def unknown(code: object) -> str:
    """The sentence for an unregistered code: a did-you-mean when one is close, and the registered codes."""
    _load()
    close = difflib.get_close_matches(str(code), _codes, n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    return (
        f"unknown failure code {code!r}{hint}; registered codes: {', '.join(sorted(_codes))} "
        f"(a skill registers its codes with the '{ENTRY_POINT_GROUP}' entry-point group)"
    )
