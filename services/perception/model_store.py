"""Versioned, atomically written segmentation models: ``<root>/seg-v0001/{weights.pt, manifest.json}``.

A version directory is written under a temporary name and renamed into place with
``os.replace``, so a reader sees either no version or a complete one. The manifest records
the weights' size and SHA-256; loading checks both, so a truncated or corrupted file is
refused with a clear ``ModelStoreError`` and ``load_latest`` falls back to the previous
complete version.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import torch

from .part_head import ARCH as PART_ARCH
from .part_head import PartHead, PartNet
from .segmentation import ARCHITECTURES, SegModel, build_net

FORMAT = "hanging-seg/1"
_VERSION_DIR = re.compile(r"^seg-v(\d{4,})$")
MANIFEST = "manifest.json"
WEIGHTS = "weights.pt"


class ModelStoreError(RuntimeError):
    """A model version is missing, incomplete or corrupt."""


@dataclass(frozen=True, slots=True)
class Manifest:
    version: int
    classes: tuple[str, ...]
    input_size: tuple[int, int]  # (width, height)
    base_channels: int
    in_channels: int
    train_data_hash: str
    metrics: dict
    weights_sha256: str
    weights_bytes: int
    parent_version: int = 0  # the version this one was fine-tuned from (0 = from scratch)
    created_unix: float = 0.0
    arch: str = "unet3"  # network architecture (segmentation.ARCHITECTURES); old models: unet3
    # learned parts, each {concept, whole, arch, base_channels, threshold, file, sha256, bytes};
    # their classes follow the network's outputs in ``classes``
    part_heads: tuple[dict, ...] = ()

    def to_json(self) -> dict:
        return {
            "format": FORMAT,
            "version": self.version,
            "classes": list(self.classes),
            "input_size": list(self.input_size),
            "arch": {"name": self.arch, "base_channels": self.base_channels,
                     "in_channels": self.in_channels},
            "train_data_hash": self.train_data_hash,
            "metrics": self.metrics,
            "weights": {"file": WEIGHTS, "sha256": self.weights_sha256,
                        "bytes": self.weights_bytes},
            "parent_version": self.parent_version,
            "created_unix": self.created_unix,
            "part_heads": [dict(h) for h in self.part_heads],
        }

    @staticmethod
    def from_json(d: dict, where: Path) -> "Manifest":
        try:
            if d["format"] != FORMAT:
                raise ModelStoreError(f"{where}: format {d['format']!r}, expected {FORMAT!r}")
            return Manifest(
                version=int(d["version"]),
                classes=tuple(d["classes"]),
                input_size=(int(d["input_size"][0]), int(d["input_size"][1])),
                base_channels=int(d["arch"]["base_channels"]),
                in_channels=int(d["arch"]["in_channels"]),
                train_data_hash=str(d["train_data_hash"]),
                metrics=dict(d["metrics"]),
                weights_sha256=str(d["weights"]["sha256"]),
                weights_bytes=int(d["weights"]["bytes"]),
                parent_version=int(d.get("parent_version", 0)),
                created_unix=float(d.get("created_unix", 0.0)),
                arch=str(d["arch"].get("name", "unet3")),
                part_heads=tuple(_part_entry(h) for h in d.get("part_heads", ())),
            )
        except (KeyError, TypeError, ValueError, IndexError) as e:
            raise ModelStoreError(f"{where}: manifest field missing or malformed: {e!r}") from e


def _part_entry(h: dict) -> dict:
    keys = ("concept", "whole", "arch", "base_channels", "threshold", "file", "sha256", "bytes")
    missing = [k for k in keys if k not in h]
    if missing:
        raise KeyError(f"part head without {', '.join(missing)}")
    # max_share came later (session 11): older heads find parts of any size
    return {**{k: h[k] for k in keys}, "max_share": float(h.get("max_share", 1.0))}


def version_dir(root: Path | str, version: int) -> Path:
    return Path(root) / f"seg-v{version:04d}"


def versions(root: Path | str) -> list[int]:
    """Version numbers of all renamed-into-place directories (complete or not), ascending."""
    root = Path(root)
    if not root.is_dir():
        return []
    out = []
    for p in root.iterdir():
        m = _VERSION_DIR.match(p.name)
        if m and p.is_dir():
            out.append(int(m.group(1)))
    return sorted(out)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _fsync_file(path: Path) -> None:
    with open(path, "rb") as f:
        os.fsync(f.fileno())


def save_model(
    root: Path | str,
    model: SegModel,
    *,
    train_data_hash: str,
    metrics: dict,
    parent_version: int = 0,
    created_unix: float = 0.0,
) -> Manifest:
    """Write ``model`` as the next version under ``root``; returns its manifest."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    version = max(versions(root), default=0) + 1
    tmp = root / f".tmp-seg-v{version:04d}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        weights = tmp / WEIGHTS
        torch.save(model.net.state_dict(), weights)
        _fsync_file(weights)
        heads = []
        for head in model.parts:
            hw = tmp / f"part-{head.concept}.pt"
            torch.save(head.net.state_dict(), hw)
            _fsync_file(hw)
            heads.append({"concept": head.concept, "whole": head.whole, "arch": PART_ARCH,
                          "base_channels": head.net.base, "threshold": float(head.threshold),
                          "max_share": float(head.max_share),
                          "file": hw.name, "sha256": _sha256(hw), "bytes": hw.stat().st_size})
        manifest = Manifest(
            version=version,
            classes=tuple(model.classes),
            input_size=tuple(model.input_size),
            base_channels=model.net.base,
            in_channels=model.net.in_channels,
            train_data_hash=train_data_hash,
            metrics=metrics,
            weights_sha256=_sha256(weights),
            weights_bytes=weights.stat().st_size,
            parent_version=parent_version,
            created_unix=created_unix,
            arch=model.net.arch,
            part_heads=tuple(heads),
        )
        (tmp / MANIFEST).write_text(json.dumps(manifest.to_json(), indent=2))
        _fsync_file(tmp / MANIFEST)
        final = version_dir(root, version)
        os.replace(tmp, final)  # fails if another writer took this version meanwhile
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return manifest


def read_manifest(path: Path | str) -> Manifest:
    path = Path(path)
    mpath = path / MANIFEST
    if not mpath.is_file():
        raise ModelStoreError(f"{path}: no {MANIFEST} (incomplete model directory)")
    try:
        data = json.loads(mpath.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ModelStoreError(f"{mpath}: unreadable manifest: {e}") from e
    return Manifest.from_json(data, mpath)


def load_model(path: Path | str) -> tuple[SegModel, Manifest]:
    """Load one version directory, verifying the weights against its manifest."""
    path = Path(path)
    manifest = read_manifest(path)
    _check_file(path / WEIGHTS, manifest.weights_bytes, manifest.weights_sha256)
    if manifest.arch not in ARCHITECTURES:
        raise ModelStoreError(
            f"{path}: architecture {manifest.arch!r} is not known to this version of perception"
            f" (known: {sorted(ARCHITECTURES)}); update the code or train a new model"
        )
    if manifest.metrics.get("part_of") and not manifest.part_heads:
        raise ModelStoreError(f"{path}: a part learnt into the network's head by an older part "
                              "learner; this version finds parts with part heads: learn it again")
    n_out = len(manifest.classes) - len(manifest.part_heads)
    net = build_net(manifest.arch, n_out, manifest.base_channels, manifest.in_channels)
    _load_state(net, path / WEIGHTS)
    model = SegModel(net, manifest.classes[:n_out], manifest.input_size, manifest.version)
    for h in manifest.part_heads:
        if h["arch"] != PART_ARCH:
            raise ModelStoreError(f"{path}: part head {h['concept']}: architecture {h['arch']!r} "
                                  f"unknown (known: {PART_ARCH})")
        _check_file(path / h["file"], int(h["bytes"]), str(h["sha256"]))
        head_net = PartNet(int(h["base_channels"]))
        _load_state(head_net, path / h["file"])
        try:
            model = model.with_part(PartHead(h["concept"], h["whole"], head_net,
                                             float(h["threshold"]), h["max_share"]))
        except ValueError as e:
            raise ModelStoreError(f"{path}: {e}") from e
    if model.classes != manifest.classes:
        raise ModelStoreError(f"{path}: classes {manifest.classes} do not end with the part heads' "
                              f"concepts in order")
    return model, manifest


def _check_file(wpath: Path, size_expected: int, sha256: str) -> None:
    if not wpath.is_file():
        raise ModelStoreError(f"{wpath.parent}: {wpath.name} missing")
    size = wpath.stat().st_size
    if size != size_expected:
        raise ModelStoreError(f"{wpath}: {size} bytes, manifest says {size_expected} (truncated or"
                              " half-written)")
    if _sha256(wpath) != sha256:
        raise ModelStoreError(f"{wpath}: SHA-256 does not match the manifest (corrupt)")


def _load_state(net: torch.nn.Module, wpath: Path) -> None:
    try:
        net.load_state_dict(torch.load(wpath, map_location="cpu", weights_only=True))
    except Exception as e:  # torch raises many types for bad pickles and shape mismatches
        raise ModelStoreError(f"{wpath}: weights do not load into the manifest's network: {e}") from e
    net.eval()


def load_latest(root: Path | str) -> tuple[SegModel, Manifest, list[str]]:
    """Newest version that loads cleanly; also returns the errors of newer ones it skipped."""
    skipped: list[str] = []
    for v in reversed(versions(root)):
        try:
            model, manifest = load_model(version_dir(root, v))
            return model, manifest, skipped
        except ModelStoreError as e:
            skipped.append(str(e))
    detail = "; ".join(skipped) if skipped else "no seg-vNNNN directories"
    raise ModelStoreError(f"no loadable model under {root}: {detail}")


def load_newer(root: Path | str, current_version: int) -> tuple[SegModel | None, Manifest | None, list[str]]:
    """For live reload: the newest loadable version above ``current_version`` (or None), and
    the errors of the newer ones refused. The caller keeps its model when None comes back."""
    skipped: list[str] = []
    for v in reversed(versions(root)):
        if v <= current_version:
            break
        try:
            model, manifest = load_model(version_dir(root, v))
            return model, manifest, skipped
        except ModelStoreError as e:
            skipped.append(str(e))
    return None, None, skipped
