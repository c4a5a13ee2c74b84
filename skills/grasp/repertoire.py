"""Repertoire files: the trajectories QD training found, in a form deployment uses without the training code.

One ``.npz`` file per (platform, object): a JSON header (format name, version, platform, object, ``T_W_Osim``,
how it was made) and arrays. Per trajectory: TCP poses (world frame of the simulation, concatenated with offsets),
synergy, closing index, quality, success, descriptor (TCP at first touch, object frame), robustness (NaN when not
measured) and the genome and seed that produced it. Corrupt files, newer versions and files for another platform are
rejected with a clear ``RepertoireError``: the loader checks the header's fields, every array's shape, dtype kind and
finiteness, that every pose is rigid (``adapt.check_transforms``: orthonormal rotation, det +1, last row 0 0 0 1)
and, from version 2 on, a SHA-256 of the header and the arrays that the writer puts in the header. Version-1 files
(the shipped ones predate the hash) pass every other check and are read without it.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from qdgrasp.errors import QDGraspError
from qdgrasp.skills.grasp.adapt import AdaptError, check_transforms

if TYPE_CHECKING:
    from qdgrasp.skills.context import SkillContext

FORMAT = "qdgrasp-repertoire"
VERSION = 2  # 2: the header carries "sha256"
HASHED_FROM = 2  # the first version whose files must carry the hash
ARRAYS = ("poses", "offsets", "synergy", "closing_index", "quality", "success", "descriptor", "robustness", "genome")


class RepertoireError(QDGraspError):
    """A repertoire file is unreadable, of an unsupported version, or for another platform or object."""


class NoFaceRepertoire(RepertoireError):
    """The platform has repertoires for the object, but none for the face it rests on."""


@dataclass(frozen=True)
class Trajectory:
    tcp_poses: np.ndarray  # (M,4,4), world frame of the simulation (O_sim)
    synergy: str
    closing_index: int
    quality: float
    success: bool
    descriptor: np.ndarray
    robustness: float
    genome: np.ndarray


@dataclass
class Repertoire:
    platform: str
    object: str
    T_W_Osim: np.ndarray
    trajectories: list[Trajectory]
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.trajectories)

    def __iter__(self):
        return iter(self.trajectories)

    def cells(self) -> set[tuple[int, ...]]:
        """The distinct archive cells (descriptor grid of the training run) the trajectories occupy."""
        lower = np.array(self.meta.get("archive_lower", [0.0, 0.0, 0.0]))
        upper = np.array(self.meta.get("archive_upper", [1.0, 1.0, 1.0]))
        shape = np.array(self.meta.get("archive_shape", [1, 1, 1]))
        out = set()
        for t in self.trajectories:
            idx = np.clip(np.floor((t.descriptor - lower) / (upper - lower) * shape).astype(int), 0, shape - 1)
            out.add(tuple(int(i) for i in idx))
        return out

    @property
    def face(self) -> int:
        """The stable face (``objects.faces``) the object rested on in training: the header's ``face``, or, in files
        from before faces were recorded, the face of ``T_W_Osim``."""
        if "face" in self.meta:
            return int(self.meta["face"])
        from qdgrasp.objects.faces import face_of

        return face_of(self.object, self.T_W_Osim)

    def robustness_interval(self) -> tuple[np.ndarray, np.ndarray]:
        """The 95 % Wilson interval of every trajectory's robustness (NaN where not measured), over its own trial
        count (``robustness_trials_each``: the top ones get confirmation trials) or the file's."""
        from qdgrasp.skills.grasp.select import wilson

        each = self.meta.get("robustness_trials_each")
        n = each if each is not None and len(each) == len(self) else int(self.meta.get("robustness_trials") or 0)
        return wilson([t.robustness for t in self.trajectories], n)

    def subset(self, keep: Sequence[int], **meta) -> Repertoire:
        """The trajectories at ``keep``, in order, with the header's per-trajectory entries kept aligned;
        ``meta``: header entries to add."""
        keep = [int(i) for i in keep]
        header = {**self.meta, **meta}
        each = header.get("robustness_trials_each")
        if each is not None and len(each) == len(self):
            header["robustness_trials_each"] = [each[i] for i in keep]
        return Repertoire(self.platform, self.object, self.T_W_Osim, [self.trajectories[i] for i in keep], header)

    @property
    def synergies(self) -> list[str]:
        return sorted({t.synergy for t in self.trajectories})

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        syn = self.synergies
        lengths = [len(t.tcp_poses) for t in self.trajectories]
        header = {
            "format": FORMAT,
            "version": VERSION,
            "platform": self.platform,
            "object": self.object,
            "T_W_Osim": np.asarray(self.T_W_Osim).tolist(),
            "synergies": syn,
            "count": len(self),
            **self.meta,
        }
        arrays = {
            "poses": np.concatenate([t.tcp_poses for t in self.trajectories])
            if self.trajectories
            else np.zeros((0, 4, 4)),
            "offsets": np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
            "synergy": np.array([syn.index(t.synergy) for t in self.trajectories], np.int16),
            "closing_index": np.array([t.closing_index for t in self.trajectories], np.int32),
            "quality": np.array([t.quality for t in self.trajectories]),
            "success": np.array([t.success for t in self.trajectories], bool),
            "descriptor": np.array([t.descriptor for t in self.trajectories]).reshape(-1, 3),
            "robustness": np.array([t.robustness for t in self.trajectories]),
            "genome": np.array([t.genome for t in self.trajectories]).reshape(len(self), -1),
        }
        header["sha256"] = content_hash(header, arrays)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(tmp, header=np.array(json.dumps(header)), **arrays)
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path, platform: str | None = None, obj: str | None = None) -> Repertoire:
        """Read a repertoire; ``platform``/``obj``, if given, must match the file's."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                header = json.loads(str(data["header"]))
                arrays = {k: data[k] for k in ARRAYS}
        except FileNotFoundError:
            raise RepertoireError(f"{path}: no such repertoire file") from None
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
            raise RepertoireError(f"{path}: not a readable repertoire file ({exc})") from None
        if not isinstance(header, dict) or header.get("format") != FORMAT:
            found = header.get("format") if isinstance(header, dict) else header
            raise RepertoireError(f"{path}: not a qdgrasp repertoire (format {found!r})")
        if not isinstance(header.get("version"), int) or isinstance(header["version"], bool) or header["version"] < 1:
            raise RepertoireError(f"{path}: header field 'version' must be an integer >= 1 (corrupt file?)")
        if header["version"] > VERSION:
            raise RepertoireError(
                f"{path}: written by a newer qdgrasp (format version {header['version']}; this "
                f"one reads up to {VERSION}): upgrade qdgrasp"
            )
        _check_header(path, header)
        hashed = header["version"] >= HASHED_FROM or "sha256" in header
        if hashed and header.get("sha256") != content_hash(header, arrays):
            raise RepertoireError(f"{path}: content hash mismatch (header sha256): corrupt or edited file")
        if platform is not None and header["platform"] != platform:
            raise RepertoireError(f"{path}: repertoire is for platform '{header['platform']}', not '{platform}'")
        if obj is not None and header["object"] != obj:
            raise RepertoireError(f"{path}: repertoire is for object '{header['object']}', not '{obj}'")
        _check_arrays(path, header, arrays)
        n, off, T = header["count"], arrays["offsets"], arrays["poses"]
        syn = header["synergies"]
        trajectories = [
            Trajectory(
                T[off[i] : off[i + 1]],
                syn[int(arrays["synergy"][i])],
                int(arrays["closing_index"][i]),
                float(arrays["quality"][i]),
                bool(arrays["success"][i]),
                arrays["descriptor"][i],
                float(arrays["robustness"][i]),
                arrays["genome"][i],
            )
            for i in range(n)
        ]
        meta = {
            k: v
            for k, v in header.items()
            if k not in ("format", "version", "platform", "object", "T_W_Osim", "synergies", "count", "sha256")
        }
        return cls(header["platform"], header["object"], np.array(header["T_W_Osim"]), trajectories, meta)


def content_hash(header: dict, arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 of the header (without its own "sha256") and of every array's dtype, shape and bytes."""
    h = hashlib.sha256(json.dumps({k: v for k, v in header.items() if k != "sha256"}, sort_keys=True).encode())
    for name in ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _check_header(path: Path, header) -> None:
    def bad(what: str) -> RepertoireError:
        return RepertoireError(f"{path}: header field {what} (corrupt file?)")

    for key in ("platform", "object"):
        if not isinstance(header.get(key), str) or not header[key]:
            raise bad(f"'{key}' must be a name, found {header.get(key)!r}")
    count = header.get("count")
    if not isinstance(count, int) or isinstance(count, bool) or count < 0:
        raise bad(f"'count' must be an integer >= 0, found {count!r}")
    syn = header.get("synergies")
    if not isinstance(syn, list) or not all(isinstance(x, str) for x in syn) or len(set(syn)) != len(syn):
        raise bad(f"'synergies' must be a list of distinct names, found {syn!r}")
    try:
        T = np.array(header.get("T_W_Osim"), float)
    except (TypeError, ValueError):
        raise bad("'T_W_Osim' is not a 4x4 matrix") from None
    if T.shape != (4, 4):
        raise bad(f"'T_W_Osim' is not a 4x4 transform (shape {T.shape})")
    try:
        check_transforms(T, "T_W_Osim")
    except AdaptError as exc:
        raise bad(f"'T_W_Osim' is not a rigid transform ({exc})") from None


def _check_arrays(path: Path, header: dict, arrays: dict[str, np.ndarray]) -> None:
    n, syn = header["count"], header["synergies"]

    def bad(what: str) -> RepertoireError:
        return RepertoireError(f"{path}: array {what} (corrupt file?)")

    kinds = {"offsets": "iu", "synergy": "iu", "closing_index": "iu", "success": "b"}
    for name in ARRAYS:
        a = arrays[name]
        if a.dtype.kind not in kinds.get(name, "f"):
            raise bad(f"'{name}' has dtype {a.dtype}")
    ndim = {"poses": 3, "descriptor": 2, "genome": 2}
    for name in ARRAYS:
        if arrays[name].ndim != ndim.get(name, 1):
            raise bad(f"'{name}' has shape {arrays[name].shape}")
    off, T = arrays["offsets"], arrays["poses"]
    if T.shape[1:] != (4, 4):
        raise bad(f"'poses' has shape {T.shape}, not (M, 4, 4)")
    if len(off) != n + 1 or off[0] != 0 or off[-1] != len(T) or np.any(np.diff(off) < 1):
        raise bad(f"'offsets' does not split {len(T)} poses into {n} non-empty trajectories")
    for name in ARRAYS[2:]:
        if len(arrays[name]) != n:
            raise bad(f"'{name}' has {len(arrays[name])} rows for {n} trajectories")
    if arrays["descriptor"].shape[1:] != (3,):
        raise bad(f"'descriptor' has shape {arrays['descriptor'].shape}, not (n, 3)")
    if n and (arrays["synergy"].min() < 0 or arrays["synergy"].max() >= len(syn)):
        raise bad(f"'synergy' indexes outside the header's {len(syn)} synergies")
    ci = arrays["closing_index"]
    if n and (ci.min() < 0 or np.any(ci >= np.diff(off))):
        raise bad("'closing_index' points outside its trajectory")
    for name in ("poses", "quality", "descriptor", "genome"):
        if not np.all(np.isfinite(arrays[name])):
            raise bad(f"'{name}' holds NaN or infinite values")
    if np.any(np.isinf(arrays["robustness"])):  # NaN: not measured
        raise bad("'robustness' holds infinite values")
    try:
        check_transforms(T, "poses")
    except AdaptError:
        for i in range(n):  # name the first bad pose (the same check, pose by pose)
            for j in range(off[i], off[i + 1]):
                try:
                    check_transforms(T[j], "pose")
                except AdaptError as exc:
                    raise bad(f"'poses': pose {j - off[i]} of trajectory {i} is not rigid ({exc})") from None


def repertoire_files(platform, obj: str) -> list[Path]:
    """The files ``platform`` ships for ``obj``: ``<obj>.npz`` (any face, its header says which) and
    ``<obj>@<face>.npz`` (one per further face)."""
    folder = platform.folder / "repertoires"
    main = [folder / f"{obj}.npz"] if (folder / f"{obj}.npz").is_file() else []
    return main + sorted(folder.glob(f"{obj}@*.npz"), key=lambda p: p.stem)


def find_repertoire(platform, obj: str, face: int | None = None) -> Repertoire:
    """The repertoire shipped in ``platform``'s folder for object ``obj`` resting on ``face`` (None: the file
    ``repertoires/<obj>.npz``, whatever face it covers). NoFaceRepertoire when the object has repertoires but not
    for that face."""
    folder = platform.folder / "repertoires"
    path = folder / f"{obj}.npz"
    files = repertoire_files(platform, obj)
    if face is not None and files:
        by_name = folder / f"{obj}@{face}.npz"
        for f in [by_name] if by_name.is_file() else files:
            rep = Repertoire.load(f, platform=platform.name, obj=obj)
            if rep.face == face:
                return rep
        if by_name.is_file():
            raise RepertoireError(f"{by_name}: covers face {rep.face}, not face {face} (misnamed file?)")
        have = sorted(Repertoire.load(f).face for f in files)
        raise NoFaceRepertoire(
            f"platform '{platform.name}' has no repertoire for '{obj}' resting on its face {face} (faces covered: "
            f"{', '.join(map(str, have))}); train one with: qdgrasp train --platform {platform.name} --object {obj} "
            f"--face {face} --out {by_name}"
        )
    if not path.exists():
        have = sorted(p.stem for p in folder.glob("*.npz")) if folder.is_dir() else []
        raise RepertoireError(
            f"platform '{platform.name}' has no repertoire for '{obj}' (it has: {', '.join(have) or 'none'}); "
            f"train one with: qdgrasp train --platform {platform.name} --object {obj} --out {path}"
        )
    return Repertoire.load(path, platform=platform.name, obj=obj)


def mission_repertoire(ctx: SkillContext, obj: str, face: int | None = None) -> Repertoire:
    """``find_repertoire`` for the mission's platform, loaded once per mission (kept in the context's cache)."""
    loaded = ctx.cache.setdefault("grasp.repertoires", {})
    key = obj if face is None else (obj, face)
    if key not in loaded:
        loaded[key] = find_repertoire(ctx.platform, obj, face)
    return loaded[key]
