"""Who may command the robot: the run secret, signed setpoint chunks and their check.

Any process that reaches a cell's zenoh can put a well-formed ``robot/setpoints`` chunk,
so the robot (the sim, or an adapter) executes a chunk only if it carries a valid tag
under the run's secret (robot-adapter contract v2, docs/robot-adapter.md
"Authentication"):

- ``launch`` makes a :class:`RunSecret` per run -- a public ``run_id`` and a private
  ``key`` -- and writes it to ``run-secret`` (mode 0600) in the run folder; the rc and
  the robot read it from there (``--secret-file PATH`` or the environment variable
  :data:`SECRET_ENV`). The key is never on the wire and never in the MCAP.
- The rc signs every chunk it puts (:class:`ChunkSigner`): ``seq`` counts 1, 2, ...
  over every put, resends included, ``run_id`` is the secret's, and the tag is
  HMAC-SHA256 under the key over every byte of the encoded chunk before the tag field,
  which is appended last (field 10, 32 bytes). The tag covers exactly the bytes that
  are decoded and executed: no re-encoding, so an adapter in any language checks it.
- The robot checks every chunk (:class:`ChunkVerifier`) before anything else and
  refuses, counted under its own :class:`AuthFailure`: an unsigned chunk, one from
  another run (its ``run_id``), a bad tag, or a ``seq`` not above the last one it took
  (a replay). A resend is a new put with a new ``seq``, so it is never a replay.
"""

from __future__ import annotations

import dataclasses
import hashlib
import hmac
import os
import secrets
import stat
import tomllib
from enum import StrEnum
from pathlib import Path
from typing import Final

from vision_rc.errors import ConfigError
from vision_rc.wire.messages import SetpointChunk

__all__ = ["AUTH_DETAIL", "KEY_BYTES", "RUN_ID_BYTES", "SECRET_ENV", "SECRET_FILE_NAME",
           "TAG_BYTES", "AuthFailure", "ChunkSigner", "ChunkVerifier", "RunSecret",
           "secret_path", "tag_of"]

#: the environment variable that names the secret file when ``--secret-file`` is not given
SECRET_ENV: Final = "VISION_RC_SECRET_FILE"
#: the file ``launch`` writes in the run folder
SECRET_FILE_NAME: Final = "run-secret"
RUN_ID_BYTES: Final = 16
KEY_BYTES: Final = 32
#: HMAC-SHA256
TAG_BYTES: Final = 32
#: the protobuf key and length of the tag field as appended: field 10, length-delimited
_TAG_HEADER: Final = bytes([(10 << 3) | 2, TAG_BYTES])


class AuthFailure(StrEnum):
    """Why the robot refused a chunk before looking at its setpoints (``sim/status.refused``)."""

    #: no tag: an unsigned chunk (a log written before contract v2, a hand-made chunk)
    UNSIGNED = "unsigned"
    #: signed for another run (its ``run_id`` is not this run's)
    OTHER_RUN = "other_run"
    #: the tag does not match: a forged or altered chunk, or the wrong key
    AUTH = "auth"
    #: ``seq`` not above the last one taken: the same signed chunk sent again
    REPLAYED = "replayed"


#: what each failure means, for the log line of a refused chunk
AUTH_DETAIL: Final = {
    AuthFailure.UNSIGNED: "unsigned (no tag); this robot takes signed chunks only",
    AuthFailure.OTHER_RUN: "signed for another run (its run_id is not this run's)",
    AuthFailure.AUTH: "its tag does not match its bytes under this run's key (forged or "
                      "altered)",
    AuthFailure.REPLAYED: "its sequence number is not above the last one taken (a replay)",
}


@dataclasses.dataclass(frozen=True, repr=False)
class RunSecret:
    """One run's ``run_id`` (public: it is on the wire) and ``key`` (private)."""

    run_id: bytes
    key: bytes

    def __post_init__(self) -> None:
        if len(self.run_id) != RUN_ID_BYTES or len(self.key) != KEY_BYTES:
            raise ConfigError(f"a run secret has a {RUN_ID_BYTES}-byte run_id and a "
                              f"{KEY_BYTES}-byte key; got {len(self.run_id)} and "
                              f"{len(self.key)} bytes")

    def __repr__(self) -> str:  # never the key, not even in a traceback
        return f"RunSecret(run_id={self.run_id.hex()}, key=<hidden>)"

    @classmethod
    def new(cls) -> RunSecret:
        return cls(secrets.token_bytes(RUN_ID_BYTES), secrets.token_bytes(KEY_BYTES))

    def write(self, path: Path) -> Path:
        """Write it to ``path``, readable by its owner only (0600 from the start)."""
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            os.fchmod(f.fileno(), 0o600)
            f.write("# vision_rc run secret: signs robot/setpoints (docs/robot-adapter.md, "
                    "Authentication).\n# Keep it private: mode 0600, never on the wire.\n"
                    f'run_id = "{self.run_id.hex()}"\nkey = "{self.key.hex()}"\n')
        return path

    @classmethod
    def load(cls, path: Path) -> RunSecret:
        """Read a secret file; refused if others may read it or it is malformed."""
        try:
            mode = path.stat().st_mode
            text = path.read_text()
        except OSError as exc:
            raise ConfigError(f"secret file {path}: {exc.strerror or exc}; expected the "
                              f"{SECRET_FILE_NAME} file launch writes in the run folder") from exc
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            raise ConfigError(f"secret file {path} has mode {stat.S_IMODE(mode):04o}: others may "
                              f"read it; expected 0600 (chmod 600 {path})")
        try:
            data = tomllib.loads(text)
            secret = cls(bytes.fromhex(data["run_id"]), bytes.fromhex(data["key"]))
        except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"secret file {path}: not a run secret ({exc}); expected "
                              f'run_id = "<{2 * RUN_ID_BYTES} hex digits>" and key = '
                              f'"<{2 * KEY_BYTES} hex digits>"') from None
        return secret


def secret_path(option: Path | None) -> Path | None:
    """The secret file to use: ``--secret-file``, else :data:`SECRET_ENV`, else None."""
    if option is not None:
        return option
    env = os.environ.get(SECRET_ENV)
    return Path(env) if env else None


def tag_of(key: bytes, body: bytes) -> bytes:
    """HMAC-SHA256 of ``body`` under ``key``."""
    return hmac.new(key, body, hashlib.sha256).digest()


class ChunkSigner:
    """The sender's side: numbers and signs every chunk it puts (resends included)."""

    def __init__(self, secret: RunSecret) -> None:
        self._secret = secret
        self.seq = 0  #: the last sequence number used

    def sign(self, chunk: SetpointChunk) -> bytes:
        """The wire bytes of ``chunk`` with the next ``seq``, the run id and the tag."""
        self.seq += 1
        body = dataclasses.replace(chunk, seq=self.seq, run_id=self._secret.run_id,
                                   tag=b"").encode()
        return body + _TAG_HEADER + tag_of(self._secret.key, body)


class ChunkVerifier:
    """The robot's side: checks a decoded chunk against the bytes it came in."""

    def __init__(self, secret: RunSecret) -> None:
        self._secret = secret
        self.last_seq = 0  #: the highest sequence number taken

    def check(self, payload: bytes, chunk: SetpointChunk) -> AuthFailure | None:
        """None if ``chunk`` (decoded from ``payload``) is this run's, genuine and new;
        then its ``seq`` is taken (a later chunk must have a higher one)."""
        if not chunk.tag:
            return AuthFailure.UNSIGNED
        if not hmac.compare_digest(chunk.run_id, self._secret.run_id):
            return AuthFailure.OTHER_RUN
        split = len(payload) - len(_TAG_HEADER) - TAG_BYTES
        body, header, tag = (payload[:split], payload[split:split + len(_TAG_HEADER)],
                             payload[split + len(_TAG_HEADER):])
        if (split < 0 or header != _TAG_HEADER or tag != chunk.tag
                or not hmac.compare_digest(tag, tag_of(self._secret.key, body))):
            return AuthFailure.AUTH
        if chunk.seq <= self.last_seq:
            return AuthFailure.REPLAYED
        self.last_seq = chunk.seq
        return None
