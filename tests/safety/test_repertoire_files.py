"""Issue 12, item 9: corrupt repertoire files must not load. Each case takes a real shipped repertoire, breaks one
thing in it, and expects a RepertoireError naming the file and what is wrong. Reproductions: before, a non-rigid or
mirrored pose, a NaN quality, an out-of-range closing index or synergy, or a wrong-shaped descriptor loaded."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import shipped_repertoire

from qdgrasp.skills.grasp.repertoire import VERSION, Repertoire, RepertoireError

ROOT = Path(__file__).resolve().parents[2]


def shipped() -> Path:
    """A shipped mug repertoire (the first discovered platform's that has one)."""
    return shipped_repertoire("mug")[1]


def _read(path: Path) -> tuple[dict, dict]:
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    return json.loads(str(arrays.pop("header"))), arrays


def _unhashed(header: dict) -> dict:
    """The header as a version-1 file has it (no hash), so that a corruption meets the checks behind the hash."""
    return {**{k: v for k, v in header.items() if k != "sha256"}, "version": 1}


def _write(path: Path, header: dict, arrays: dict) -> Path:
    np.savez(path, header=np.array(json.dumps(header)), **arrays)
    return path


def _scale(a):
    a = a.copy()
    a[3, :3, :3] *= 1.01
    return a


def _mirror(a):
    a = a.copy()
    a[5, :3, 0] *= -1.0
    return a


def _last_row(a):
    a = a.copy()
    a[2, 3, 0] = 0.1
    return a


def _set(key, index, value):
    def change(a):
        a = a.copy()
        a[index] = value
        return a

    return key, change


CORRUPTIONS = {
    "scaled rotation": (("poses", _scale), "pose 3 of trajectory 0 is not rigid"),
    "mirrored pose": (("poses", _mirror), "is not rigid"),
    "last row": (("poses", _last_row), "is not rigid"),
    "NaN pose": (_set("poses", (4, 0, 3), np.nan), "'poses' holds NaN"),
    "NaN quality": (_set("quality", 0, np.nan), "'quality' holds NaN"),
    "inf genome": (_set("genome", (1, 2), np.inf), "'genome' holds NaN or infinite"),
    "inf robustness": (_set("robustness", 0, np.inf), "'robustness' holds infinite"),
    "closing index": (_set("closing_index", 0, 10_000), "'closing_index' points outside"),
    "negative closing index": (_set("closing_index", 0, -1), "'closing_index' points outside"),
    "synergy index": (_set("synergy", 0, 7), "'synergy' indexes outside"),
    "descriptor shape": (("descriptor", lambda a: a[:, :2].copy()), "'descriptor' has shape"),
    "offsets": (_set("offsets", 1, 0), "'offsets' does not split"),
    "pose dtype": (("poses", lambda a: a.astype(np.int64)), "'poses' has dtype"),
    "rows": (("quality", lambda a: a[:-1].copy()), "'quality' has"),
}


@pytest.mark.parametrize("case", list(CORRUPTIONS))
def test_a_corrupt_array_is_refused(tmp_path, case):
    (key, change), words = CORRUPTIONS[case]
    header, arrays = _read(shipped())
    arrays[key] = change(arrays[key])
    path = _write(tmp_path / "mug.npz", _unhashed(header), arrays)
    with pytest.raises(RepertoireError, match=r"mug\.npz") as info:
        Repertoire.load(path)
    assert words in str(info.value)


HEADERS = {
    "count type": (lambda h: {**h, "count": "126"}, "'count' must be an integer"),
    "synergies": (lambda h: {**h, "synergies": ["close", 3]}, "'synergies' must be a list"),
    "T_W_Osim": (lambda h: {**h, "T_W_Osim": (2 * np.eye(4)).tolist()}, "'T_W_Osim' is not a rigid"),
    "T_W_Osim shape": (lambda h: {**h, "T_W_Osim": [[1, 0], [0, 1]]}, "'T_W_Osim' is not a 4x4"),
    "platform": (lambda h: {**h, "platform": None}, "'platform' must be a name"),
    "version": (lambda h: {**h, "version": "1"}, "'version' must be an integer"),
    "not an object": (lambda h: [h], "not a qdgrasp repertoire"),
}


@pytest.mark.parametrize("case", list(HEADERS))
def test_a_corrupt_header_is_refused(tmp_path, case):
    change, words = HEADERS[case]
    header, arrays = _read(shipped())
    path = _write(tmp_path / "mug.npz", change(header), arrays)
    with pytest.raises(RepertoireError, match=r"mug\.npz") as info:
        Repertoire.load(path)
    assert words in str(info.value)


def test_the_writer_hashes_and_the_loader_checks_the_hash(tmp_path):
    name, path = shipped_repertoire("mug")
    rep = Repertoire.load(path, platform=name, obj="mug")
    path = rep.save(tmp_path / "mug.npz")
    header, arrays = _read(path)
    assert header["version"] == VERSION >= 2 and len(header["sha256"]) == 64
    back = Repertoire.load(path, platform=name, obj="mug")  # contents round-trip unchanged
    assert "sha256" not in back.meta
    for a, b in zip(rep, back, strict=True):
        np.testing.assert_array_equal(a.tcp_poses, b.tcp_poses)
        assert (a.quality, a.closing_index, a.synergy) == (b.quality, b.closing_index, b.synergy)
    # a plausible, valid-looking edit: a better quality for one trajectory
    arrays["quality"] = arrays["quality"].copy()
    arrays["quality"][0] += 0.1
    with pytest.raises(RepertoireError, match="content hash mismatch"):
        Repertoire.load(_write(tmp_path / "edited.npz", header, arrays))
    # a header edit (the platform) is caught too, and so is a hash removed from a version-2 file
    _, arrays = _read(path)
    with pytest.raises(RepertoireError, match="content hash mismatch"):
        Repertoire.load(_write(tmp_path / "renamed.npz", {**header, "object": "bowl"}, arrays))
    unhashed = {k: v for k, v in header.items() if k != "sha256"}
    with pytest.raises(RepertoireError, match="content hash mismatch"):
        Repertoire.load(_write(tmp_path / "unhashed.npz", unhashed, arrays))


@pytest.mark.parametrize("path", sorted(ROOT.glob("platforms/*/repertoires/*.npz")), ids=lambda p: p.stem)
def test_shipped_files_are_hashed_or_pass_every_check_but_the_hash(path):
    """Shipped files written since the hash carry it; older ones (version 1) are read after all the other checks (a
    decision, docs/safety.md)."""
    header, _ = _read(path)
    assert (header["version"] == 1 and "sha256" not in header) or (header["version"] >= 2 and "sha256" in header)
    Repertoire.load(path, platform=path.parent.parent.name, obj=path.stem.partition("@")[0])
