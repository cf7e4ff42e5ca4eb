"""Durable exemplar store: one .npz per exemplar plus a SQLite index.

Crash safety by construction: an exemplar's file is written to a temporary name, fsynced and
renamed into place *before* its index row is committed; readers only see rows, so a crash at
any point leaves either a complete exemplar or nothing visible. On open, a recovery pass
deletes temporary files and files without a row (half-done inserts). Near-identical frames of
the same object and concept are skipped using a small perceptual hash of the object's crop.
"""

from __future__ import annotations

import hashlib
import io
import os
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hanging.files import write_atomic
from hanging.pixels import mask_pixels
from hanging.schema import Pose

SCHEMA = """
CREATE TABLE IF NOT EXISTS exemplars (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    concept TEXT NOT NULL,
    object_id TEXT NOT NULL,
    supporter_id TEXT NOT NULL,
    situation_id TEXT NOT NULL,
    frame_id INTEGER NOT NULL,
    stamp REAL NOT NULL,
    created REAL NOT NULL,
    file TEXT NOT NULL UNIQUE,
    sha256 TEXT NOT NULL,
    phash BLOB NOT NULL,
    part_pixels INTEGER NOT NULL,
    camera_pose TEXT NOT NULL DEFAULT ''
);
CREATE INDEX IF NOT EXISTS by_concept ON exemplars(concept);
CREATE TABLE IF NOT EXISTS concepts (
    concept TEXT PRIMARY KEY,
    supportee_class TEXT NOT NULL,
    supporter_class TEXT NOT NULL,
    definition TEXT NOT NULL,
    ontology_path TEXT NOT NULL,
    created REAL NOT NULL
);
"""


@dataclass(frozen=True, slots=True)
class Exemplar:
    """One observation of a functional part: the images and masks that teach it."""

    concept: str
    object_id: str
    supporter_id: str
    situation_id: str
    frame_id: int
    stamp: float
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 metres
    object_mask: np.ndarray  # (H, W) bool
    contact_mask: np.ndarray  # (H, W) bool: the raw contact pixels perception reported
    part_mask: np.ndarray  # (H, W) bool: the training label derived from the contact mask
    camera_pose: Pose | None = None  # where the camera was (how varied the views are)


@dataclass(frozen=True, slots=True)
class StoredExemplar:
    id: int
    concept: str
    object_id: str
    situation_id: str
    frame_id: int
    path: Path
    sha256: str


def _pose_text(pose: Pose | None) -> str:
    """A pose as seven numbers (position, wxyz quaternion), '' for none."""
    if pose is None:
        return ""
    return " ".join(f"{v:.5f}" for v in (*pose.position, *pose.orientation))


def _pose_of(text: str) -> Pose:
    """The pose ``_pose_text`` wrote."""
    v = [float(x) for x in text.split()]
    return Pose(tuple(v[:3]), tuple(v[3:7]))


def perceptual_hash(rgb: np.ndarray, mask: np.ndarray, size: int = 16) -> np.ndarray:
    """A 2*size*size-bit hash of the masked object crop: grey levels above the mean + the mask."""
    ys, xs = mask_pixels(mask)
    if ys.size == 0:
        return np.zeros(2 * size * size, dtype=bool)
    crop = rgb[ys.min():ys.max() + 1, xs.min():xs.max() + 1].mean(axis=2)
    m = mask[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
    yi = np.linspace(0, crop.shape[0] - 1, size).astype(int)
    xi = np.linspace(0, crop.shape[1] - 1, size).astype(int)
    g, mm = crop[np.ix_(yi, xi)], m[np.ix_(yi, xi)]
    bits = g > (g[mm].mean() if mm.any() else g.mean())
    return np.concatenate([bits.ravel() & mm.ravel(), mm.ravel()])


class ExemplarStore:
    def __init__(self, root: str | os.PathLike, dedup_bits: int = 12, recover: bool = True,
                 same_view_m: float = 0.0, same_view_deg: float = 0.0):
        """``recover=False`` for a second process that only reads (training_process.py).
        A view of an object is a duplicate of a stored one when their perceptual hashes
        differ in at most ``dedup_bits`` bits, or when the object has the same supporter and
        the camera was within ``same_view_m`` and ``same_view_deg`` of where it was for it
        (0: by the hash only)."""
        self.root = Path(root)
        self.files = self.root / "exemplars"
        self.files.mkdir(parents=True, exist_ok=True)
        self.dedup_bits = dedup_bits
        self.same_view_m, self.same_view_deg = same_view_m, same_view_deg
        self.db = sqlite3.connect(self.root / "index.sqlite", isolation_level=None,
                                  check_same_thread=False)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=FULL")
        self.db.executescript(SCHEMA)
        columns = {r[1] for r in self.db.execute("PRAGMA table_info(exemplars)")}
        if "camera_pose" not in columns:  # a store written before camera poses were kept
            self.db.execute("ALTER TABLE exemplars ADD COLUMN camera_pose TEXT NOT NULL DEFAULT ''")
        self.recovered = self._recover() if recover else 0

    def close(self) -> None:
        self.db.close()

    # --- writing ----------------------------------------------------------------------------
    def add(self, ex: Exemplar) -> int | None:
        """Store an exemplar; return its id, or None if it duplicates a stored one."""
        if not ex.part_mask.any():
            raise ValueError("exemplar has an empty part mask")
        phash = perceptual_hash(ex.rgb, ex.object_mask)
        if self._stored_like(ex.concept, ex.object_id, phash, ex.camera_pose, ex.supporter_id):
            return None
        buf = io.BytesIO()
        np.savez_compressed(buf, rgb=ex.rgb, depth=ex.depth, object_mask=ex.object_mask,
                            contact_mask=ex.contact_mask, part_mask=ex.part_mask)
        data = buf.getvalue()
        digest = hashlib.sha256(data).hexdigest()
        name = f"{ex.concept}/{int(time.time() * 1e6)}-{digest[:12]}.npz"
        final = self.files / name
        final.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(final, data)
        cur = self.db.execute(
            "INSERT INTO exemplars (concept, object_id, supporter_id, situation_id, frame_id, "
            "stamp, created, file, sha256, phash, part_pixels, camera_pose) "
            "VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
            (ex.concept, ex.object_id, ex.supporter_id, ex.situation_id, ex.frame_id, ex.stamp,
             time.time(), name, digest, phash.tobytes(), int(ex.part_mask.sum()),
             _pose_text(ex.camera_pose)))
        return int(cur.lastrowid)

    def duplicate(self, concept: str, object_id: str, rgb: np.ndarray, object_mask: np.ndarray,
                  camera_pose: Pose | None = None, supporter_id: str = "") -> bool:
        """Whether a view of ``object_id`` (on ``supporter_id``, seen from ``camera_pose``) as
        near-identical as ``add`` skips is stored (asked before a label is made: most views
        of a still mug are such)."""
        return self._stored_like(concept, object_id, perceptual_hash(rgb, object_mask), camera_pose,
                                 supporter_id)

    def _stored_like(self, concept: str, object_id: str, phash: np.ndarray,
                     camera_pose: Pose | None, supporter_id: str) -> bool:
        for other, pose_text, on in self.db.execute(
                "SELECT phash, camera_pose, supporter_id FROM exemplars WHERE concept=? AND object_id=?",
                (concept, object_id)):
            if np.count_nonzero(np.frombuffer(other, dtype=bool) != phash) <= self.dedup_bits:
                return True
            if camera_pose is not None and pose_text and on == supporter_id \
                    and self._same_view(camera_pose, _pose_of(pose_text)):
                return True
        return False

    def _same_view(self, a: Pose, b: Pose) -> bool:
        """Whether the camera stood within ``same_view_m`` and turned within ``same_view_deg``."""
        if self.same_view_m <= 0 or self.same_view_deg <= 0:
            return False
        moved = float(np.linalg.norm(np.subtract(a.position, b.position)))
        cos_half = abs(float(np.dot(a.orientation, b.orientation)))  # unit quaternions
        turned = np.degrees(2.0 * np.arccos(min(1.0, cos_half)))
        return moved <= self.same_view_m and turned <= self.same_view_deg

    def save_concept(self, concept: str, supportee_class: str, supporter_class: str,
                     definition: str, ontology_path: str) -> None:
        """Remember a concept, so a restarted service resumes without waiting to be told."""
        self.db.execute(
            "INSERT OR REPLACE INTO concepts VALUES (?,?,?,?,?,?)",
            (concept, supportee_class, supporter_class, definition, ontology_path, time.time()))

    def known_concepts(self) -> list[tuple[str, str, str, str, str]]:
        return list(self.db.execute("SELECT concept, supportee_class, supporter_class, "
                                    "definition, ontology_path FROM concepts ORDER BY created"))

    # --- reading ----------------------------------------------------------------------------
    def count(self, concept: str | None = None) -> int:
        if concept is None:
            return self.db.execute("SELECT COUNT(*) FROM exemplars").fetchone()[0]
        return self.db.execute("SELECT COUNT(*) FROM exemplars WHERE concept=?", (concept,)).fetchone()[0]

    def situations(self, concept: str) -> int:
        """How many distinct situations (a mug on a hook, watched) the concept's exemplars
        come from."""
        return self.db.execute("SELECT COUNT(DISTINCT situation_id) FROM exemplars WHERE concept=?",
                               (concept,)).fetchone()[0]

    def camera_poses(self, concept: str) -> list[Pose]:
        """Where the camera was for each of the concept's exemplars that recorded it."""
        rows = self.db.execute("SELECT camera_pose FROM exemplars WHERE concept=? AND camera_pose != ''",
                               (concept,))
        return [_pose_of(text) for (text,) in rows]

    def list(self, concept: str | None = None) -> list[StoredExemplar]:
        q = "SELECT id, concept, object_id, situation_id, frame_id, file, sha256 FROM exemplars"
        rows = self.db.execute(q + (" WHERE concept=? ORDER BY id" if concept else " ORDER BY id"),
                               (concept,) if concept else ())
        return [StoredExemplar(r[0], r[1], r[2], r[3], r[4], self.files / r[5], r[6]) for r in rows]

    def load(self, item: StoredExemplar) -> dict[str, np.ndarray]:
        data = item.path.read_bytes()
        if hashlib.sha256(data).hexdigest() != item.sha256:
            raise OSError(f"exemplar {item.id} ({item.path}) is corrupt: checksum mismatch")
        with np.load(io.BytesIO(data)) as z:
            return {k: z[k] for k in z.files}

    def checksums(self) -> dict[int, str]:
        """id -> sha256 of every stored exemplar (for before/after comparisons)."""
        return dict(self.db.execute("SELECT id, sha256 FROM exemplars"))

    def concepts(self) -> dict[str, int]:
        return dict(self.db.execute("SELECT concept, COUNT(*) FROM exemplars GROUP BY concept"))

    # --- recovery ---------------------------------------------------------------------------
    def _recover(self) -> int:
        known = {r[0] for r in self.db.execute("SELECT file FROM exemplars")}
        removed = 0
        for path in self.files.rglob("*"):
            if not path.is_file():
                continue
            rel = path.relative_to(self.files).as_posix()
            if path.name.endswith(".tmp") or rel not in known:  # half-done writes
                path.unlink()
                removed += 1
        for rel in known:
            if not (self.files / rel).exists():  # cannot happen with atomic writes; be safe
                self.db.execute("DELETE FROM exemplars WHERE file=?", (rel,))
                removed += 1
        return removed
