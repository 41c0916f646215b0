"""LogWriter / LogReader throughput for 5 KB CompressedImage messages, each as a
ratio to the bare `mcap` writer / reader on pre-serialised bytes, in the same run.

    python bench/log_io.py [--messages 20000]

Prints one JSON line. Targets: write_ratio >= 0.7, read_ratio >= 0.7.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from legnav.log import LogWriter
from legnav.log import LogReader
from legnav.schemas import LogKind, LogMetadata, messages, schema_text, serialize, topics

PAYLOAD = os.urandom(5000)
T0 = 1_700_000_000 * 10**9


def bare_write(path: Path, n: int, data: bytes) -> float:
    t = time.perf_counter()
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="bench")
        sid = w.register_schema(topics.IMAGE_TYPE, "ros2msg", schema_text(topics.IMAGE_TYPE))
        cid = w.register_channel(topics.image_topic("head"), "cdr", sid)
        for i in range(n):
            w.add_message(cid, log_time=T0 + i, data=data, publish_time=T0 + i)
        w.finish()
    return n / (time.perf_counter() - t)


def legnav_write(path: Path, n: int) -> float:
    t = time.perf_counter()
    with LogWriter(path, LogMetadata(kind=LogKind.SIM)) as log:
        for i in range(n):
            log.write_image("head", T0 + i, PAYLOAD, frame_id="head")
    return n / (time.perf_counter() - t)


def bare_read(path: Path) -> float:
    t = time.perf_counter()
    with open(path, "rb") as f:
        n = sum(1 for _ in make_reader(f).iter_messages(log_time_order=True))
    return n / (time.perf_counter() - t)


def legnav_read(path: Path, decode: bool) -> float:
    t = time.perf_counter()
    with LogReader(path) as r:
        n = sum(1 for _ in (r.decoded() if decode else r.messages()))
    return n / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--messages", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=3, help="best of N, interleaved")
    args = ap.parse_args()
    data = serialize(messages.compressed_image(T0, PAYLOAD, "head"), topics.IMAGE_TYPE)
    best = {k: 0.0 for k in ("bare_write", "legnav_write", "bare_read", "legnav_read", "legnav_read_decoded")}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            a, b = Path(tmp) / f"bare{r}.mcap", Path(tmp) / f"legnav{r}.mcap"
            best["bare_write"] = max(best["bare_write"], bare_write(a, args.messages, data))
            best["legnav_write"] = max(best["legnav_write"], legnav_write(b, args.messages))
            best["bare_read"] = max(best["bare_read"], bare_read(a))
            best["legnav_read"] = max(best["legnav_read"], legnav_read(b, decode=False))
            best["legnav_read_decoded"] = max(best["legnav_read_decoded"], legnav_read(b, decode=True))
    out = {k + "_msg_per_s": round(v) for k, v in best.items()}
    out["write_ratio"] = round(best["legnav_write"] / best["bare_write"], 3)
    out["read_ratio"] = round(best["legnav_read"] / best["bare_read"], 3)
    out["read_decoded_ratio"] = round(best["legnav_read_decoded"] / best["bare_read"], 3)
    out["messages"] = args.messages
    print(json.dumps(out))


if __name__ == "__main__":
    main()
