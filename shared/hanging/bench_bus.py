"""`hang bench bus`: Zenoh pub/sub between two processes vs a raw loopback TCP socket.

Payloads are real envelopes: a 320x240 RGB + depth Frame and a 20-triple TripleBatch.
Latency is one way, sender stamp to decoded message at the receiver (same host clock).
Throughput is a burst of frames with blocking congestion control. The same encoded bytes then
go over a plain length-prefixed TCP socket between two processes for the ratio.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import socket
import struct
import threading
import time

import numpy as np

from . import codec, keys
from .bus import BusConfig, open_session, router_config
from .schema import CameraIntrinsics, Frame, Pose, Triple, TripleBatch
from .testing import free_port


def _frame(i: int) -> Frame:
    rng = np.random.default_rng(i)
    return Frame(i, i / 15.0, "head_cam", rng.integers(0, 255, (240, 320, 3), dtype=np.uint8),
                 rng.random((240, 320), dtype=np.float32) * 3, CameraIntrinsics(320, 240, 277.0, 277.0, 160.0, 120.0),
                 Pose())


def _batch(i: int) -> TripleBatch:
    return TripleBatch(i, i / 15.0, i, tuple(Triple("contacts", f"mug_{k}", f"hook_{k}") for k in range(20)))


def _percentiles(ms: list[float]) -> dict:
    a = np.asarray(ms)
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "mean_ms": float(a.mean()), "n": int(a.size)}


# --- the sending process --------------------------------------------------------------------

def _zenoh_sender(endpoint: str, n_latency: int, n_burst: int, period_s: float) -> None:
    with open_session(BusConfig(connect=(endpoint,))) as s:
        import zenoh
        pub_f = s.declare_publisher(keys.frames("bench"), congestion_control=zenoh.CongestionControl.BLOCK)
        pub_t = s.declare_publisher(keys.triples("bench"), congestion_control=zenoh.CongestionControl.BLOCK)
        time.sleep(1.0)  # let routes settle
        frames = [_frame(i) for i in range(8)]
        for i in range(n_latency):
            pub_f.put(codec.encode(frames[i % 8], "bench", i))
            pub_t.put(codec.encode(_batch(i), "bench", i))
            time.sleep(period_s)
        payload = codec.encode(frames[0], "bench", 0)
        time.sleep(0.5)
        for i in range(n_burst):
            pub_f.put(payload)
        time.sleep(1.0)


def _tcp_sender(port: int, n_latency: int, n_burst: int, period_s: float) -> None:
    with socket.create_connection(("127.0.0.1", port)) as sock:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        frames = [_frame(i) for i in range(8)]
        for i in range(n_latency):
            p = codec.encode(frames[i % 8], "bench", i)
            sock.sendall(struct.pack("!I", len(p)) + p)
            time.sleep(period_s)
        payload = codec.encode(frames[0], "bench", 0)
        for _ in range(n_burst):
            sock.sendall(struct.pack("!I", len(payload)) + payload)


# --- the receiving side (this process) ------------------------------------------------------

def _recv_exact(conn: socket.socket, n: int) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        chunk = conn.recv(n - len(buf))
        if not chunk:
            raise ConnectionError("sender closed")
        buf += chunk
    return bytes(buf)


def bench_tcp(n_latency: int, n_burst: int, period_s: float) -> dict:
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    proc = mp.get_context("spawn").Process(target=_tcp_sender, args=(port, n_latency, n_burst, period_s))
    proc.start()
    conn, _ = srv.accept()
    lat = []
    for _ in range(n_latency):
        (n,) = struct.unpack("!I", _recv_exact(conn, 4))
        env = codec.decode_envelope(_recv_exact(conn, n))
        lat.append((time.time_ns() - env.stamp_ns) / 1e6)
    t0 = None
    for _ in range(n_burst):
        (n,) = struct.unpack("!I", _recv_exact(conn, 4))
        codec.decode_envelope(_recv_exact(conn, n))
        t0 = t0 or time.perf_counter()
    fps = (n_burst - 1) / (time.perf_counter() - t0)
    proc.join()
    conn.close()
    srv.close()
    return {"frame_latency": _percentiles(lat), "frames_per_s": fps}


def bench_zenoh(n_latency: int, n_burst: int, period_s: float) -> dict:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    frame_lat, triple_lat, burst_times = [], [], []
    done = threading.Event()
    with open_session(router_config(endpoint)), open_session(BusConfig(connect=(endpoint,))) as sub:
        def on_frame(sample):
            env = codec.decode_envelope(sample.payload.to_bytes())
            now = time.time_ns()
            if len(frame_lat) < n_latency:
                frame_lat.append((now - env.stamp_ns) / 1e6)
            else:
                burst_times.append(time.perf_counter())
                if len(burst_times) == n_burst:
                    done.set()

        def on_triples(sample):
            env = codec.decode_envelope(sample.payload.to_bytes())
            triple_lat.append((time.time_ns() - env.stamp_ns) / 1e6)

        sub.declare_subscriber(keys.frames("bench"), on_frame)
        sub.declare_subscriber(keys.triples("bench"), on_triples)
        proc = mp.get_context("spawn").Process(target=_zenoh_sender,
                                               args=(endpoint, n_latency, n_burst, period_s))
        proc.start()
        done.wait(timeout=60 + n_latency * period_s)
        proc.join(timeout=30)
    n = len(burst_times)
    fps = (n - 1) / (burst_times[-1] - burst_times[0]) if n > 1 else 0.0
    return {"frame_latency": _percentiles(frame_lat), "triples_latency": _percentiles(triple_lat),
            "frames_per_s": fps, "burst_received": n, "burst_sent": n_burst}


def run(out_path: str, n_latency: int = 300, n_burst: int = 500, period_ms: float = 10.0) -> dict:
    period = period_ms / 1000.0
    frame_bytes = len(codec.encode(_frame(0)))
    z = bench_zenoh(n_latency, n_burst, period)
    t = bench_tcp(n_latency, n_burst, period)
    result = {
        "benchmark": "bus",
        "payload_bytes": {"frame_320x240_rgb_depth": frame_bytes,
                          "triple_batch_20": len(codec.encode(_batch(0)))},
        "topology": "router + 2 peer processes on loopback, multicast scouting off",
        "zenoh": z,
        "raw_tcp": t,
        "throughput_ratio_zenoh_over_tcp": z["frames_per_s"] / t["frames_per_s"],
        "latency_ratio_p50_zenoh_over_tcp": z["frame_latency"]["p50_ms"] / t["frame_latency"]["p50_ms"],
        "aims": {"frame_p50_ms_max": 2.0, "throughput_ratio_min": 0.5},
        "cpu_count": os.cpu_count(),
    }
    with open(out_path + ".tmp", "w") as f:
        json.dump(result, f, indent=2)
    os.replace(out_path + ".tmp", out_path)
    return result
