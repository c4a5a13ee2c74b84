"""Repertoire files: the trajectories QD training found, in a form deployment uses without the training code.

One ``.npz`` file per (platform, object): a JSON header (format name, version, platform, object, ``T_W_Osim``,
how it was made) and arrays. Per trajectory: TCP poses (world frame of the simulation, concatenated with offsets),
synergy, closing index, quality, success, descriptor (TCP at first touch, object frame), robustness (NaN when not
measured) and the genome and seed that produced it. Corrupt files, newer versions and files for another platform are
rejected with a clear ``RepertoireError``.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from qdgrasp.errors import QDGraspError

FORMAT = "qdgrasp-repertoire"
VERSION = 1
ARRAYS = ("poses", "offsets", "synergy", "closing_index", "quality", "success", "descriptor", "robustness", "genome")


class RepertoireError(QDGraspError):
    """A repertoire file is unreadable, of an unsupported version, or for another platform or object."""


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
        if header.get("format") != FORMAT:
            raise RepertoireError(f"{path}: not a qdgrasp repertoire (format {header.get('format')!r})")
        if header.get("version", 0) > VERSION:
            raise RepertoireError(
                f"{path}: written by a newer qdgrasp (format version {header['version']}; this "
                f"one reads up to {VERSION}): upgrade qdgrasp"
            )
        if platform is not None and header["platform"] != platform:
            raise RepertoireError(f"{path}: repertoire is for platform '{header['platform']}', not '{platform}'")
        if obj is not None and header["object"] != obj:
            raise RepertoireError(f"{path}: repertoire is for object '{header['object']}', not '{obj}'")
        n, off = header["count"], arrays["offsets"]
        if len(off) != n + 1 or off[-1] != len(arrays["poses"]) or any(len(arrays[k]) != n for k in ARRAYS[2:]):
            raise RepertoireError(f"{path}: inconsistent arrays (corrupt file?)")
        T = np.asarray(arrays["poses"])
        if T.shape[1:] != (4, 4) or not np.all(np.isfinite(T)):
            raise RepertoireError(f"{path}: TCP poses are not finite 4x4 transforms (corrupt file?)")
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
            if k not in ("format", "version", "platform", "object", "T_W_Osim", "synergies", "count")
        }
        return cls(header["platform"], header["object"], np.array(header["T_W_Osim"]), trajectories, meta)


def find_repertoire(platform, obj: str) -> Repertoire:
    """The repertoire shipped in ``platform``'s folder for object ``obj`` (``repertoires/<obj>.npz``)."""
    folder = platform.folder / "repertoires"
    path = folder / f"{obj}.npz"
    if not path.exists():
        have = sorted(p.stem for p in folder.glob("*.npz")) if folder.is_dir() else []
        raise RepertoireError(
            f"platform '{platform.name}' has no repertoire for '{obj}' (it has: {', '.join(have) or 'none'}); "
            f"train one with: qdgrasp train --platform {platform.name} --object {obj} --out {path}"
        )
    return Repertoire.load(path, platform=platform.name, obj=obj)
