"""The recorder: every channel of the cell into one MCAP file, bytes as they came.

Chunked MCAP with compression (zstd by default, lz4 on request) and CRCs on chunks *and*
the data section (the Python writer leaves data CRCs off unless asked). The writer
flushes a chunk at least every ``flush_s`` (0.5 s) of wall time, or sooner when it
reaches ``chunk_size``, so a SIGKILL loses at most about a second and ``vision-rc log
recover`` salvages the rest; SIGINT/SIGTERM drain what has arrived and finish the file
(summary, indexes). The payloads are written exactly as received from zenoh -- the
recorder never decodes or re-encodes; schemas come from :mod:`vision_rc.wire.messages`.

Log times are wall-clock nanoseconds at arrival (what ``vision-rc play`` replays); the
simulation time is inside each message.
"""

from __future__ import annotations

import argparse
import json
import logging
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, BinaryIO

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from vision_rc import __version__
from vision_rc.config.launch import LaunchFile
from vision_rc.services.base import base_parser, serve
from vision_rc.wire.messages import TOPICS, schema_data
from vision_rc.wire.transport import Mailbox, Transport

__all__ = ["McapRecorder", "main", "run"]

log = logging.getLogger(__name__)

PROFILE = "vision_rc"
#: seconds the recording loop waits for a message before it looks at ``stop`` again
STOP_POLL_S = 0.05


class McapRecorder:
    """An MCAP writer over a file, with every channel of :data:`TOPICS` registered (each
    schema once, however many channels carry it: dedupe by name, encoding and data)."""

    def __init__(self, stream: BinaryIO, *, compression: str = "lz4",
                 chunk_size: int = 1 << 20, metadata: dict[str, str] | None = None) -> None:
        comp = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD,
                "none": CompressionType.NONE}[compression]
        self._stream = stream
        self._writer = Writer(stream, chunk_size=chunk_size, compression=comp,
                              enable_crcs=True, enable_data_crcs=True)
        self._writer.start(profile=PROFILE, library=f"vision_rc/{__version__}")
        self._channels: dict[str, int] = {}
        schemas: dict[tuple[str, str, bytes], int] = {}  # one Schema record per schema
        for name, topic in TOPICS.items():
            key = (topic.schema_name, SchemaEncoding.Protobuf, schema_data(name))
            if key not in schemas:
                schemas[key] = self._writer.register_schema(name=key[0], encoding=key[1],
                                                            data=key[2])
            schema_id = schemas[key]
            self._channels[name] = self._writer.register_channel(
                topic=topic.mcap_topic, message_encoding=MessageEncoding.Protobuf,
                schema_id=schema_id, metadata={"zenoh_key": name})
        if metadata:
            self._writer.add_metadata("vision_rc.run", metadata)
        self._sequence: dict[str, int] = dict.fromkeys(TOPICS, 0)
        self.count = 0
        self._finished = False

    def write(self, name: str, payload: bytes, log_time_ns: int) -> None:
        seq = self._sequence[name] = self._sequence[name] + 1
        self._writer.add_message(self._channels[name], log_time=log_time_ns, data=payload,
                                 publish_time=log_time_ns, sequence=seq)
        self.count += 1

    def flush(self) -> None:
        self._writer.flush()  # type: ignore[no-untyped-call]

    def finish(self) -> None:
        if not self._finished:
            self._writer.finish()  # type: ignore[no-untyped-call]
            self._stream.flush()
            self._finished = True


def run_metadata(launch: LaunchFile) -> dict[str, str]:
    sched = launch.schedule
    meta = {k: json.dumps(v) for k, v in launch.summary_header().items()}
    meta.update({
        "cell": launch.cell, "mode": launch.cell_config.mode,
        "lead_in_knots": str(sched.lead_in_knots), "warm_up_knots": str(sched.warm_up_knots),
        "r": str(launch.cell_config.r),
        "camera_rate_hz": str(launch.cell_config.camera_rate_hz),
        "launch_file": launch.path.read_text() if launch.path.is_file() else "",
        "cell_file": launch.cell_config.path.read_text(),
    })
    return meta


def run(launch: LaunchFile, transport: Transport, stop: threading.Event, *,
        out: Path, flush_s: float = 0.5, chunk_size: int = 1 << 20) -> int:
    out.parent.mkdir(parents=True, exist_ok=True)
    inbox: Mailbox[tuple[str, bytes, int]] = Mailbox()
    received = 0

    def on_message(name: str, payload: bytes) -> None:
        inbox.put((name, payload, time.time_ns()))

    with open(out, "wb") as stream:
        rec = McapRecorder(stream, compression=launch.compression, chunk_size=chunk_size,
                           metadata=run_metadata(launch))
        try:
            sub = transport.subscribe_cell(on_message)
            transport.declare_alive("recorder")
            log.info("recording vrc/%s/** to %s", launch.cell, out)
            last_flush = time.monotonic()
            busy = 0.0
            while not stop.is_set():  # polled, so a stop with nothing arriving is quick
                item = inbox.recv(timeout=min(flush_s, STOP_POLL_S))
                t0 = time.perf_counter()
                if item is not None:
                    _write(rec, item)
                    received += 1
                if time.monotonic() - last_flush >= flush_s:
                    rec.flush()
                    last_flush = time.monotonic()
                busy += time.perf_counter() - t0
            sub.close()
            while (item := inbox.try_recv()) is not None:  # drain what already arrived
                _write(rec, item)
                received += 1
        finally:
            rec.finish()
    log.info("wrote %d messages to %s", received, out)
    log.info("timing: writing (chunking, %s compression, CRCs) %.2f s", launch.compression, busy)
    return 0


def _write(rec: McapRecorder, item: tuple[str, bytes, int]) -> None:
    rec.write(*item)


def _options(args: argparse.Namespace) -> dict[str, Any]:
    return {"out": args.out, "flush_s": args.flush_s}


def main(argv: Sequence[str] | None = None) -> int:
    parser = base_parser("recorder", __doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/latest/run.mcap"),
                        help="MCAP file to write (default runs/latest/run.mcap)")
    parser.add_argument("--flush-s", type=float, default=0.5,
                        help="flush a chunk at least this often (s)")
    return serve("recorder", argv, parser, run, _options)
