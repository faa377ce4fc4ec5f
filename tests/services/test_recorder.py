"""The recorder's MCAP writer: zstd chunks as mcap's own writer makes them."""

from __future__ import annotations

import io

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk

from vision_rc.services.recorder import McapRecorder
from vision_rc.wire.messages import TRUTH_ERROR


def test_every_zstd_chunk_is_what_zstandard_compress_makes_of_its_records() -> None:
    out = io.BytesIO()
    rec = McapRecorder(out, compression="zstd", chunk_size=4096)
    for k in range(200):
        rec.write(TRUTH_ERROR, bytes(range(k % 256)) * 8, log_time_ns=1000 + k)
    rec.finish()
    out.seek(0)
    summary = make_reader(out).get_summary()
    assert summary is not None and len(summary.chunk_indexes) > 3
    for index in summary.chunk_indexes:
        out.seek(index.chunk_start_offset + 9)  # past the opcode and the record length
        chunk = Chunk.read(ReadDataStream(out))
        records = zstandard.decompress(chunk.data, chunk.uncompressed_size)
        assert chunk.compression == "zstd"
        assert chunk.data == zstandard.compress(records)  # level 3, the same bytes
    out.seek(0)
    assert sum(1 for _ in make_reader(out).iter_messages()) == 200
