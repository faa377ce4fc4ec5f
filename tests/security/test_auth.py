"""The run secret and the signed setpoint chunk, as logic: only the run's own signer's
chunks pass, each once; resends pass because each put is signed anew."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from vision_rc.adapters.contract import Refusal
from vision_rc.errors import ConfigError, DecodeError
from vision_rc.wire import messages as m
from vision_rc.wire.auth import (
    SECRET_ENV,
    AuthFailure,
    ChunkSigner,
    ChunkVerifier,
    RunSecret,
    secret_path,
)

SECRET = RunSecret.new()


def chunk(start: int = 0, rows: int = 5) -> m.SetpointChunk:
    return m.SetpointChunk(start, 1_000_000, np.full((rows, 6), 0.1), 0, start // 100)


def check(verifier: ChunkVerifier, payload: bytes) -> AuthFailure | None:
    return verifier.check(payload, m.SetpointChunk.decode(payload))


def test_a_chunk_signed_by_the_runs_signer_passes_and_decodes_to_its_setpoints():
    payload = ChunkSigner(SECRET).sign(chunk())
    decoded = m.SetpointChunk.decode(payload)
    assert check(ChunkVerifier(SECRET), payload) is None
    np.testing.assert_array_equal(decoded.positions, chunk().positions)
    assert (decoded.seq, decoded.run_id, len(decoded.tag)) == (1, SECRET.run_id, 32)


def test_an_unsigned_chunk_is_refused_as_unsigned():
    payload = chunk().encode()
    assert m.SetpointChunk.decode(payload).tag == b""
    assert check(ChunkVerifier(SECRET), payload) == AuthFailure.UNSIGNED


def test_a_well_formed_chunk_signed_with_another_key_is_refused_as_auth():
    forger = ChunkSigner(RunSecret(SECRET.run_id, RunSecret.new().key))
    assert check(ChunkVerifier(SECRET), forger.sign(chunk())) == AuthFailure.AUTH


@pytest.mark.parametrize("where", [0, 10, -40, -1])
def test_a_signed_chunk_with_one_byte_changed_is_refused(where):
    payload = bytearray(ChunkSigner(SECRET).sign(chunk()))
    payload[where] ^= 0x01
    try:
        decoded = m.SetpointChunk.decode(bytes(payload))
    except DecodeError:  # a byte that breaks the encoding: refused as decode, before auth
        return
    assert ChunkVerifier(SECRET).check(bytes(payload), decoded) is not None


def test_bytes_appended_after_the_tag_are_refused_as_auth():
    payload = ChunkSigner(SECRET).sign(chunk())
    knot_zero = b"\x38\x00"  # field 7 (knot) = 0: still a well-formed chunk
    assert check(ChunkVerifier(SECRET), payload + knot_zero) == AuthFailure.AUTH


def test_a_captured_chunk_sent_again_is_refused_as_replayed():
    signer, verifier = ChunkSigner(SECRET), ChunkVerifier(SECRET)
    first = signer.sign(chunk(0))
    assert check(verifier, first) is None
    assert check(verifier, signer.sign(chunk(5))) is None
    assert check(verifier, first) == AuthFailure.REPLAYED


def test_a_chunk_of_another_run_is_refused_as_other_run_even_with_a_valid_tag():
    other = RunSecret.new()
    assert check(ChunkVerifier(SECRET), ChunkSigner(other).sign(chunk())) == AuthFailure.OTHER_RUN


def test_a_resend_is_a_new_put_with_a_new_sequence_number_and_passes():
    signer, verifier = ChunkSigner(SECRET), ChunkVerifier(SECRET)
    original = chunk(0)
    sends = [signer.sign(original), signer.sign(chunk(5)), signer.sign(original)]
    assert [check(verifier, p) for p in sends] == [None, None, None]
    assert [m.SetpointChunk.decode(p).seq for p in sends] == [1, 2, 3]


def test_every_auth_failure_is_a_refusal_reason_of_the_contract():
    assert {f.value for f in AuthFailure} <= {r.value for r in Refusal}


def test_the_secret_file_is_written_0600_and_read_back(tmp_path):
    path = SECRET.write(tmp_path / "run-secret")
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    loaded = RunSecret.load(path)
    assert loaded == SECRET
    assert SECRET.key.hex() not in repr(loaded)


def test_a_secret_file_others_may_read_is_refused_naming_chmod(tmp_path):
    path = SECRET.write(tmp_path / "run-secret")
    os.chmod(path, 0o644)
    with pytest.raises(ConfigError, match="chmod 600"):
        RunSecret.load(path)


def test_a_malformed_secret_file_is_refused_saying_what_it_needs(tmp_path):
    path = tmp_path / "run-secret"
    path.write_text('run_id = "00"\n')
    path.chmod(0o600)
    with pytest.raises(ConfigError, match="hex digits"):
        RunSecret.load(path)


def test_the_secret_file_comes_from_the_option_else_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(SECRET_ENV, str(tmp_path / "from-env"))
    assert secret_path(tmp_path / "given") == tmp_path / "given"
    assert secret_path(None) == tmp_path / "from-env"
    monkeypatch.delenv(SECRET_ENV)
    assert secret_path(None) is None
