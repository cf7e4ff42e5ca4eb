"""The demo's Rerun recording (``recording.rrd``): what the agent saw and believed, whole run.

Written while the demo runs and streamed to the file, so it covers the whole story at no cost
in memory (it used to be built at the end from the observer's last 40 frames: the trials,
where things go wrong, had mostly scrolled out). A frame is kept at most every ``every_s``
seconds of simulation time: its RGB (JPEG), depth (millimetres), the perceived objects as a
segmentation whose labels are their ids, and the triples perception answered for it. Every
belief change is kept, on the ``iteration`` timeline. ``rerun recording.rrd`` replays it.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from hanging.schema import Frame, MaskSet, TripleBatch


class RunRecorder:
    def __init__(self, path: Path | str, every_s: float = 1.0):
        import rerun as rr
        self.rr, self.every_s = rr, every_s
        self.rec = rr.RecordingStream("hanging_around_demo")
        self.rec.save(str(path))
        self.frames = 0  # frames recorded
        self._last_stamp = -np.inf
        self._last_id: int | None = None
        self._lock = threading.Lock()  # the bus calls in from several threads

    def frame(self, frame: Frame, masks: MaskSet, triples: TripleBatch | None = None) -> None:
        """Record ``frame`` with what perception saw in it, unless one was recorded less than
        ``every_s`` before it."""
        rr = self.rr
        with self._lock:
            if frame.stamp - self._last_stamp < self.every_s:
                return
            self._last_stamp, self._last_id = frame.stamp, frame.frame_id
            self._at_frame(frame.frame_id, frame.stamp)
            self.rec.log("camera/rgb", rr.Image(frame.rgb).compress(jpeg_quality=85))
            depth_mm = np.clip(np.nan_to_num(frame.depth) * 1000.0, 0, 65535).astype(np.uint16)
            self.rec.log("camera/depth", rr.DepthImage(depth_mm, meter=1000.0))
            seg = np.zeros(frame.depth.shape, np.uint16)
            for i, m in enumerate(masks.objects, start=1):
                seg[m.mask] = i
            self.rec.log("camera/objects", rr.AnnotationContext(
                [(i, m.object_id) for i, m in enumerate(masks.objects, start=1)]))
            self.rec.log("camera/objects", rr.SegmentationImage(seg))
            self.frames += 1
        if triples is not None:
            self.triples(triples)

    def triples(self, batch: TripleBatch) -> None:
        """Perception's answer for the frame last recorded (others are not recorded)."""
        with self._lock:
            if batch.frame_id != self._last_id:
                return
            self._at_frame(batch.frame_id, self._last_stamp)
            self.rec.log("beliefs/triples", self.rr.TextLog("; ".join(t.text() for t in batch.triples)))

    def change(self, iteration: int, text: str) -> None:
        with self._lock:
            self.rec.reset_time()
            self.rec.set_time("iteration", sequence=iteration)
            self.rec.log("beliefs/changes", self.rr.TextLog(text))

    def close(self) -> None:
        """Write what is buffered and finish the file (its footer: without it, Rerun's
        `rrd verify` refuses the file)."""
        with self._lock:
            self.rec.flush()
            self.rec.disconnect()

    def _at_frame(self, frame_id: int, stamp: float) -> None:
        # times are per thread in Rerun: each record sets all of its own
        self.rec.reset_time()
        self.rec.set_time("frame", sequence=frame_id)
        self.rec.set_time("sim_time", duration=float(stamp))
