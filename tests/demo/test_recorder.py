"""The demo's Rerun recording, written while it runs (services/demo/recorder.py)."""

import subprocess
import sys
from pathlib import Path

import numpy as np

from hanging.schema import (CameraIntrinsics, Frame, MaskSet, ObjectMask, Pose, Triple,
                            TripleBatch)
from services.demo.recorder import RunRecorder

RERUN = Path(sys.executable).with_name("rerun")


def frame(i: int, stamp: float) -> tuple[Frame, MaskSet]:
    rgb = np.full((24, 32, 3), 10 * i % 250, np.uint8)
    depth = np.full((24, 32), 1.5, np.float32)
    depth[0, 0] = np.nan  # a pixel without a return must not break the millimetre image
    mug = np.zeros((24, 32), bool)
    mug[5:10, 5:12] = True
    f = Frame(i, stamp, "head_cam", rgb, depth, CameraIntrinsics(32, 24, 30.0, 30.0, 16.0, 12.0),
              Pose((0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0)))
    return f, MaskSet(i, stamp, (ObjectMask("mug_1", "Mug", mug),))


def test_frames_are_kept_at_most_every_interval_and_the_file_is_a_valid_recording(tmp_path):
    path = tmp_path / "recording.rrd"
    now = [0.0]
    rec = RunRecorder(path, every_s=1.0, clock=lambda: now[0])
    for i in range(31):  # 15 Hz for two seconds; the stamps start again after 1 s (a reset)
        now[0] = i / 15.0
        f, ms = frame(i, (i % 15) / 15.0)
        rec.frame(f, ms)
        rec.triples(TripleBatch(i, f.stamp, 1, (Triple("contacts", "mug_1", "table_1"),)))
    rec.change(7, "+Support support(mug_1,table_1)")
    rec.close()
    rec.close()  # the demo closes it at the report and again on the way out
    now[0] = 10.0
    rec.frame(*frame(99, 9.0))  # after closing: nothing, no error
    assert rec.frames == 3  # at 0, 1 and 2 s
    assert path.stat().st_size > 0
    # Rerun's own check that the file loads and reads correctly
    done = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    printed = subprocess.run([str(RERUN), "rrd", "print", str(path)], capture_output=True,
                             text=True, timeout=120).stdout
    assert "camera/rgb" in printed and "beliefs/changes" in printed
