"""The project's protobuf types come from the checked-in ``wire/proto/vision_rc.proto``:
the generated module is what protoc makes of it, and a log written before the ``.proto``
existed (field numbers then taken from list order) decodes to the values it was written
with."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from vision_rc.wire import messages as m
from vision_rc.wire.proto import vision_rc_pb2

ROOT = Path(__file__).resolve().parents[2]
PROTO = ROOT / "src" / "vision_rc" / "wire" / "proto" / "vision_rc.proto"
DATA = ROOT / "tests" / "data"
#: the descriptor's file name: the one the MCAP schema records have always carried
PROTO_NAME = "vision_rc/messages.proto"


def serialized_descriptor_of(generated: Path) -> bytes:
    """The FileDescriptorProto a generated ``*_pb2.py`` registers (read, not imported)."""
    for node in ast.walk(ast.parse(generated.read_text())):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr == "AddSerializedFile"):
            return bytes(ast.literal_eval(node.args[0]))
    raise AssertionError(f"{generated} registers no serialized file")


def test_the_checked_in_module_is_what_protoc_makes_of_the_proto(tmp_path):
    protoc = pytest.importorskip(
        "grpc_tools.protoc", reason="grpcio-tools (protoc) is not installed; it is in the "
        "[test] extra")
    status = protoc.main(["protoc", f"-I{PROTO_NAME}={PROTO}", f"--python_out={tmp_path}",
                          PROTO_NAME])
    assert status == 0, f"protoc failed on {PROTO}"
    regenerated = serialized_descriptor_of(tmp_path / "vision_rc" / "messages_pb2.py")
    assert regenerated == vision_rc_pb2.DESCRIPTOR.serialized_pb, (
        "wire/proto/vision_rc_pb2.py is stale: regenerate it with the command at the top "
        "of vision_rc.proto")


def test_every_project_message_is_the_generated_class():
    assert m.SetpointChunkMsg is vision_rc_pb2.SetpointChunk
    assert m.SimStatusMsg.DESCRIPTOR.file.name == PROTO_NAME
    names = {t.schema_name for t in m.TOPICS.values() if t.schema_name.startswith("vision_rc.")}
    assert names == {"vision_rc.SetpointChunk", "vision_rc.PoseError", "vision_rc.TruthError",
                     "vision_rc.ControlPoints", "vision_rc.RcStatus", "vision_rc.SimStatus"}


def test_field_numbers_are_those_of_the_logs_written_before_the_proto():
    numbers = {f.name: f.number for f in m.SimStatusMsg.DESCRIPTOR.fields}
    assert numbers == {"stamp_ns": 1, "sample": 2, "knot": 3, "health": 4, "underruns": 5,
                       "refused": 6, "message": 7, "buffer_end": 8}
    numbers = {f.name: f.number for f in m.RcStatusMsg.DESCRIPTOR.fields}
    assert numbers["refused"] == 12 and numbers["message"] == 13


def read_log(path: Path) -> tuple[dict[str, bytes], dict[str, list[object]]]:
    schemas: dict[str, bytes] = {}
    decoded: dict[str, list[object]] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            name = channel.topic.removeprefix("/")
            assert schema is not None
            schemas[name] = bytes(schema.data)
            decoded.setdefault(name, []).append(m.decode(name, message.data))
    return schemas, decoded


def test_a_log_written_before_the_proto_decodes_to_the_values_it_was_written_with():
    expected = json.loads((DATA / "cell_n12.expected.json").read_text())
    _, decoded = read_log(DATA / "cell_n12.mcap")
    tracker = {e.via_index: e for e in decoded[m.TRACKER_ERROR]
               if isinstance(e, m.PoseError)}
    truth = {e.via_index: e for e in decoded[m.TRUTH_ERROR] if isinstance(e, m.TruthError)}
    assert sorted(tracker) == sorted(truth) == list(range(expected["n"]))
    for row in expected["vias"]:
        e, t = tracker[row["via_index"]], truth[row["via_index"]]
        assert (e.stamp_ns, e.cycle, e.accepted, e.reason) == (row["stamp_ns"], 0, True, "")
        np.testing.assert_array_equal(e.error, row["tracker_error"])
        assert 0.9 < e.quality <= 1.0
        assert (t.stamp_ns, t.cycle) == (row["stamp_ns"], 0)
        np.testing.assert_array_equal(t.error, row["true_error"])
    # the last fields of a message, as the code before the .proto decoded them
    first = truth[0]
    assert (first.span_pos_max, first.span_rot_max) == (0.027816485137782003,
                                                        0.05447404062878881)
    assert tracker[0].quality == 0.9871911833945086


def fields_of(schema: bytes) -> dict[tuple[str, str, str], tuple[int, int, int, str]]:
    """``(file, message, field) -> (number, type, label, type name)`` of a schema record."""
    from google.protobuf.descriptor_pb2 import FileDescriptorSet

    fds = FileDescriptorSet.FromString(schema)
    out = {}
    for file in fds.file:
        for message in file.message_type:
            for f in message.field:
                out[(file.name, message.name, f.name)] = (f.number, f.type, f.label,
                                                          f.type_name)
    return out


def test_the_schema_records_written_now_keep_every_field_of_an_old_log():
    """Fields are only ever added (the .proto's rule): every field an old log's schema
    record names is in today's record, with its number and type, so Foxglove decodes the
    old log with either."""
    schemas, _ = read_log(DATA / "cell_n12.mcap")
    for name, data in schemas.items():
        now, then = fields_of(m.schema_data(name)), fields_of(data)
        assert {k: now.get(k) for k in then} == then, f"schema of {name} changed a field"


def test_a_setpoint_chunk_gained_its_authentication_fields_with_new_numbers():
    numbers = {f.name: f.number for f in m.SetpointChunkMsg.DESCRIPTOR.fields}
    assert numbers == {"start_sample": 1, "sample_period_ns": 2, "n_samples": 3,
                       "n_joints": 4, "positions": 5, "cycle": 6, "knot": 7, "seq": 8,
                       "run_id": 9, "tag": 10}
