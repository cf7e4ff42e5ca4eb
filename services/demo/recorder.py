"""The demo's Rerun recording (``recording.rrd``): what the agent saw and believed, whole run.

Written while the demo runs and streamed to the file, so it covers the whole story at no cost
in memory (it used to be built at the end from the observer's last 40 frames: the trials,
where things go wrong, had mostly scrolled out). A frame is kept at most every ``every_s``
seconds: its RGB (JPEG), depth (millimetres), the perceived objects as a segmentation whose
labels are their ids, and the triples perception answered for it. Every belief change is
kept. All of it lies on the ``demo_time`` timeline (seconds since the recording began, by the
clock: the simulation's time and frame ids start again at each trial's reset); belief changes
also on ``iteration``. ``rerun recording.rrd`` replays it.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from hanging.schema import Frame, MaskSet, TripleBatch


class RunRecorder:
    def __init__(self, path: Path | str, every_s: float = 1.0, clock=time.monotonic):
        import rerun as rr
        self.rr, self.every_s, self._clock = rr, every_s, clock
        self.rec = rr.RecordingStream("hanging_around_demo")
        self.rec.save(str(path))
        self.frames = 0  # frames recorded
        self._t0 = clock()
        self._last_t = -np.inf  # demo time of the last frame recorded
        self._last_id: int | None = None
        self._lock = threading.Lock()  # the bus calls in from several threads
        self._closed = False

    def frame(self, frame: Frame, masks: MaskSet, triples: TripleBatch | None = None) -> None:
        """Record ``frame`` with what perception saw in it, unless one was recorded less than
        ``every_s`` before."""
        rr = self.rr
        with self._lock:
            now = self._clock() - self._t0
            if self._closed or now - self._last_t < self.every_s:
                return
            self._last_t, self._last_id = now, frame.frame_id
            self._at(now)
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
            if self._closed or batch.frame_id != self._last_id:
                return
            self._last_id = None  # once
            self._at(self._last_t)
            self.rec.log("beliefs/triples", self.rr.TextLog("; ".join(t.text() for t in batch.triples)))

    def change(self, iteration: int, text: str) -> None:
        with self._lock:
            if self._closed:
                return
            self._at(self._clock() - self._t0)
            self.rec.set_time("iteration", sequence=iteration)
            self.rec.log("beliefs/changes", self.rr.TextLog(text))

    def close(self) -> None:
        """Write what is buffered and finish the file (its footer: without it, Rerun's
        `rrd verify` refuses the file). Once; later calls and records do nothing."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self.rec.flush()
            self.rec.disconnect()

    def _at(self, demo_s: float) -> None:
        # times are per thread in Rerun: each record sets all of its own
        self.rec.reset_time()
        self.rec.set_time("demo_time", duration=demo_s)
