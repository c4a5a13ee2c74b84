"""``qdgrasp platform new``: a new platform folder copied from the template or from an existing platform."""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

from qdgrasp.errors import ConfigError, NotFoundError
from qdgrasp.platforms.loader import BUILTIN_DIR, CONFIG_FILE, TEMPLATE_DIR, discover, load_platform

NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")
SKIP = shutil.ignore_patterns("__pycache__", "repertoires", "*.pyc")


def default_dir() -> Path:
    """Where new platforms go: the first QDGRASP_PLATFORM_PATH entry if set, else the built-in folder."""
    extra = [p for p in os.environ.get("QDGRASP_PLATFORM_PATH", "").split(os.pathsep) if p]
    return Path(extra[0]) if extra else BUILTIN_DIR


def new_platform(name: str, source: str = "template", dest_dir: Path | None = None) -> Path:
    """Copy ``source`` (template or a platform name) to ``dest_dir/name``, set its name, validate the copy."""
    if not NAME_RE.match(name):
        raise ConfigError(
            f"platform name must match {NAME_RE.pattern} (lower case, digits, underscores); found '{name}'"
        )
    if name in discover() or name == "template":
        raise ConfigError(f"a platform named '{name}' already exists; choose another name")
    if source == "template":
        src = TEMPLATE_DIR
    else:
        platforms = discover()
        if source not in platforms:
            raise NotFoundError(f"unknown source platform '{source}'; use 'template' or one of {sorted(platforms)}")
        src = platforms[source]
    dest = Path(dest_dir or default_dir()) / name
    if dest.exists():
        raise ConfigError(f"{dest} already exists; remove it or choose another name")
    shutil.copytree(src, dest, ignore=SKIP)
    config = dest / CONFIG_FILE
    text = config.read_text()
    config.write_text(re.sub(r"^name:.*$", f"name: {name}", text, count=1, flags=re.M))
    try:
        load_platform(dest)
    except Exception:
        shutil.rmtree(dest)
        raise
    return dest
