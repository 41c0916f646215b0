"""LogWriter: standard readers read it, threads lose nothing, crashes lose at most the open chunk."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from legnav.errors import LogError
from legnav.log import LogWriter
from legnav.log import LogReader
from legnav.schemas import LogKind, LogMetadata, messages, topics

from logfactory import T0_NS, jpeg_of


def test_log_reads_in_mcap_with_ros2_decoding(walk_log) -> None:
    path = walk_log(steps=3)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        seen: dict[str, int] = {}
        for schema, channel, _msg, decoded in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic == topics.ACTION:
                assert decoded.source == 0 and decoded.action == 0
            if channel.topic == topics.image_topic("head"):
                assert decoded.format == "jpeg" and bytes(decoded.data[:2]) == b"\xff\xd8"
        assert seen[topics.STEP] == 4 and seen[topics.ACTION] == 3 and seen[topics.image_topic("waist")] == 4
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["legnav"]["kind"] == "sim"


def test_log_opens_in_rerun_with_images_as_images(walk_log) -> None:
    import rerun.chunk as rc

    path = walk_log(steps=3)
    rows_by_entity: dict[str, int] = {}
    image_columns = set()
    for chunk in rc.McapReader(path).stream():
        cols = [f.name for f in chunk.to_record_batch().schema]
        if any(c.startswith("EncodedImage:blob") for c in cols):
            image_columns.add(chunk.entity_path)
            rows_by_entity[chunk.entity_path] = rows_by_entity.get(chunk.entity_path, 0) + chunk.num_rows
    assert image_columns == {f"/camera/{c}/image/compressed" for c in ("head", "chest", "waist")}
    assert all(n == 4 for n in rows_by_entity.values())


def test_three_writer_threads_lose_nothing(tmp_path: Path) -> None:
    path = tmp_path / "threads.mcap"
    n = 400
    jpg = jpeg_of(1)
    with LogWriter(path, LogMetadata(kind=LogKind.HUMAN), chunk_size_bytes=16 * 1024) as log:

        def source(cam: str, offset: int) -> None:
            for i in range(n):
                t = T0_NS + i * 33_000_000 + offset
                log.write(topics.image_topic(cam), messages.compressed_image(t, jpg), log_time_ns=t)

        threads = [threading.Thread(target=source, args=(c, k)) for k, c in enumerate(("head", "chest", "waist"))]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=60)
    with LogReader(path) as r:
        assert not r.truncated
        counts = r.message_counts()
        assert counts == {topics.image_topic(c): n for c in ("head", "chest", "waist")}
        times = [m.log_time_ns for m in r.messages()]
        assert times == sorted(times) and len(times) == 3 * n


def test_refuses_to_overwrite_a_recording(walk_log) -> None:
    path = walk_log()
    before = path.read_bytes()
    with pytest.raises(LogError, match="already exists"):
        LogWriter(path, LogMetadata(kind=LogKind.SIM))
    assert path.read_bytes() == before


def test_write_after_close_is_an_error(tmp_path: Path) -> None:
    log = LogWriter(tmp_path / "x.mcap", LogMetadata(kind=LogKind.SIM))
    log.close()
    with pytest.raises(LogError, match="after close"):
        log.write(topics.STEP, messages.step(1, 0))


def test_idle_chunk_is_flushed_within_the_period(tmp_path: Path) -> None:
    flushed: list[int] = []
    with LogWriter(
        tmp_path / "idle.mcap", LogMetadata(kind=LogKind.SIM), flush_period_s=0.2, on_flush=flushed.append
    ) as log:
        log.write(topics.STEP, messages.step(1, 0), log_time_ns=1)
        deadline = time.monotonic() + 3.0
        while not flushed and time.monotonic() < deadline:
            time.sleep(0.05)
        assert flushed == [1], "an idle open chunk must reach the file within about the flush period"


CHILD = textwrap.dedent(
    """
    import sys, threading, time
    from legnav.log import LogWriter
    from legnav.log import exit_on_signals
    from legnav.schemas import LogMetadata, messages, topics
    jpg = bytes(range(256)) * 20
    stop = threading.Event()
    def report(n):
        print(n, flush=True)
    def camera(log):  # a source thread, as in `legnav record`
        i = 0
        while not stop.is_set() and i < 200000:
            t = 10**18 + i * 1000
            log.write(topics.image_topic("head"), messages.compressed_image(t, jpg), log_time_ns=t)
            i += 1
            time.sleep(0.0005)
    log = LogWriter(sys.argv[1], LogMetadata(kind="human"), chunk_size_bytes=32 * 1024, on_flush=report)
    try:
        with exit_on_signals(), log:
            worker = threading.Thread(target=camera, args=(log,))
            worker.start()
            try:
                while worker.is_alive():
                    worker.join(0.1)
            finally:
                stop.set()
                worker.join()
    except (KeyboardInterrupt, SystemExit):
        pass
    print("done", log.messages_written, flush=True)
    """
)


def _start_child(path: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True, stderr=subprocess.PIPE
    )


def _wait_for_flushes(proc: subprocess.Popen, k: int) -> int:
    last = 0
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        last = int(line)
        k -= 1
        if k <= 0:
            return last
    proc.kill()
    pytest.fail("child recorder never flushed")


def test_sigkill_then_recover_keeps_every_flushed_message(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc = _start_child(path)
    flushed = _wait_for_flushes(proc, 4)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    fixed = tmp_path / "fixed.mcap"
    before = path.read_bytes()
    out = subprocess.run(
        [sys.executable, "-m", "legnav", "recover", str(path), "-o", str(fixed)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    kept = int(out.stdout.split()[1])
    assert kept >= flushed
    assert path.read_bytes() == before, "recover must never modify the original"
    with LogReader(fixed) as r:
        assert not r.truncated and r.metadata.kind.value == "human"
        stamps = [m.log_time_ns for m in r.messages()]
    assert len(stamps) == kept
    assert stamps == [10**18 + i * 1000 for i in range(kept)], "the kept messages are exactly the first ones"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_finalises_an_indexed_log_with_every_message(tmp_path: Path, sig: int) -> None:
    path = tmp_path / "stopped.mcap"
    proc = _start_child(path)
    _wait_for_flushes(proc, 2)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    written = int(out.strip().splitlines()[-1].split()[1])
    with LogReader(path) as r:
        assert not r.truncated, err
        assert r.message_counts() == {topics.image_topic("head"): written}
