"""A run log in segments (issue 15): what a restarted recorder leaves, read as one log.

The recorded short-cell log (one cycle) is split in two mid-cycle and written again with
the recorder's own writer as ``run.mcap`` and ``run-1.mcap``: ``report`` reads the two
as the whole run (the same summary as the single file), ``segment_messages`` yields every
message once in log-time order, and ``merge`` joins them into one file. Every file holds
one schema record per schema, however many channels carry it.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader

from vision_rc.apps.logtools import (
    check_log,
    crashed_name,
    merge,
    segment_messages,
    segment_name,
    segments,
)
from vision_rc.apps.report import read_run, summary
from vision_rc.services.recorder import McapRecorder
from vision_rc.wire import messages as m

pytestmark = pytest.mark.faults

DATA = Path(__file__).resolve().parents[1] / "data"
LOG = DATA / "cell_n12.mcap"


def _messages(path: Path) -> list[tuple[str, bytes, int]]:
    with open(path, "rb") as f:
        return [(c.topic.lstrip("/"), bytes(msg.data), msg.log_time)
                for _s, c, msg in make_reader(f).iter_messages(log_time_order=True)]


def _metadata(path: Path) -> dict[str, str]:
    with open(path, "rb") as f:
        return next(dict(r.metadata) for r in make_reader(f).iter_metadata()
                    if r.name == "vision_rc.run")


def _write(path: Path, items, metadata) -> None:
    with open(path, "wb") as stream:
        rec = McapRecorder(stream, metadata=metadata)
        for item in items:
            rec.write(*item)
        rec.finish()


def _schemas(path: Path) -> list[tuple[str, str, bytes]]:
    with open(path, "rb") as f:
        found = make_reader(f).get_summary()
    assert found is not None
    return [(s.name, s.encoding, bytes(s.data)) for s in found.schemas.values()]


@pytest.fixture
def split(tmp_path) -> tuple[Path, list[tuple[str, bytes, int]]]:
    items = _messages(LOG)
    cut = next(i for i, (name, payload, _t) in enumerate(items)
               if name == m.TRUTH_ERROR and m.decode(name, payload).via_index == 6)
    meta = _metadata(LOG)
    first = tmp_path / "run.mcap"
    _write(first, items[:cut], meta)
    _write(segment_name(first, 1), items[cut:], meta)
    return first, items


def test_segments_are_named_after_the_first_and_listed_while_they_exist(tmp_path):
    first = tmp_path / "run.mcap"
    assert segment_name(first, 0) == first
    assert segment_name(first, 2) == tmp_path / "run-2.mcap"
    assert crashed_name(segment_name(first, 1)) == tmp_path / "run-1.crashed.mcap"
    first.touch()
    segment_name(first, 1).touch()
    segment_name(first, 3).touch()  # after a gap: not part of the run
    crashed_name(first).touch()
    assert segments(first) == [first, tmp_path / "run-1.mcap"]


def test_report_reads_two_segments_as_the_whole_run(split):
    first, _items = split
    both = read_run(first)
    assert both.segments == [first, segment_name(first, 1)]
    whole = read_run(LOG)
    assert summary(both) == summary(whole) and summary(whole)["cycles"]
    assert both.topics == whole.topics
    assert len(read_run(segment_name(first, 1)).segments) == 1  # a segment alone reads too


def test_segment_messages_yield_every_message_once_in_log_time_order(split):
    first, items = split
    got = [(c.topic.lstrip("/"), bytes(msg.data), msg.log_time)
           for _s, c, msg in segment_messages(first)]
    assert got == items


def test_one_schema_record_per_schema_and_merge_keeps_it(split, tmp_path):
    first, items = split
    distinct = {t.schema_name for t in m.TOPICS.values()}
    assert len(distinct) < len(m.TOPICS)  # some channels share a schema
    for path in (first, segment_name(first, 1)):
        schemas = _schemas(path)
        assert len(schemas) == len(set(schemas)) == len(distinct)
    joined = tmp_path / "joined.mcap"
    assert merge(segments(first), joined) == len(items)
    check_log(joined)
    merged = _schemas(joined)  # merge registers the schemas of the channels it writes
    used = {m.topic_of(name).schema_name for name, _p, _t in items}
    assert len(merged) == len(set(merged)) == len(used)
    assert summary(read_run(joined)) == summary(read_run(LOG))
