"""BagReader: messages of a rosbag2 MCAP bag (folder or single .mcap), robust to damaged files.

Reads bags written by ``Rosbag2McapWriter`` and by real ``ros2 bag record -s mcap``. Records are
walked sequentially (our own framing loop over the ``mcap`` package's record parsers) instead of
trusting the summary section, because the summary is exactly what a killed recorder or a cut
copy lacks: every complete record before the damage is still delivered, and the point where the
file broke is reported precisely (file, byte offset, what was expected there) with a
:class:`BagReadError` raised *after* the readable messages were yielded.

Typed access: :meth:`BagReader.deserialize` uses ``rosidl_runtime_py.utilities.get_message``
when installed, else imports ``pkg.msg`` directly; a type that cannot be imported yields ``None``
(and is listed in :attr:`BagReader.unknown_types`) instead of failing the whole bag.
"""
from __future__ import annotations

import importlib
import io
import pathlib
import re
import struct
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Iterable, Iterator

if TYPE_CHECKING:
    from mcap.records import McapRecord

MAGIC = b"\x89MCAP0\r\n"
_RECORD_LIMIT = 4 * 2**30


class BagReadError(RuntimeError):
    """A bag file could not be read (completely). ``kind``: not_found, not_mcap, truncated, corrupt."""

    def __init__(self, kind: str, path, offset: int | None, detail: str, messages_read: int = 0):
        self.kind = kind
        self.path = pathlib.Path(path)
        self.offset = offset
        self.detail = detail
        self.messages_read = messages_read
        where = f" at byte {offset}" if offset is not None else ""
        super().__init__(f"{kind} bag file {self.path}{where}: {detail} "
                         f"({messages_read} messages were read before this point)")


@dataclass(frozen=True)
class TopicInfo:
    name: str
    type_name: str
    serialization_format: str
    offered_qos_profiles: list = field(default_factory=list, hash=False, compare=False)
    type_hash: str = ""
    message_count: int | None = None
    schema_encoding: str = ""
    schema_text: str = ""


@dataclass(frozen=True)
class BagMessage:
    topic: str
    type_name: str
    log_time: int          # ns, rosbag2 recv_timestamp
    publish_time: int      # ns, rosbag2 send_timestamp
    sequence: int
    data: bytes            # serialized (CDR) payload
    file: pathlib.Path
    offset: int            # byte offset of the record (or of its chunk) in ``file``


def _file_index(path: pathlib.Path) -> tuple:
    match = re.search(r"_(\d+)\.mcap$", path.name)
    return (int(match.group(1)) if match else -1, path.name)


def message_class(type_name: str):
    """The Python class of a ROS message type, or None when it is not importable here."""
    try:
        from rosidl_runtime_py.utilities import get_message
    except ImportError:
        get_message = None
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3:
        return None
    try:
        if get_message is not None:
            return get_message("/".join(parts))
        return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])
    except (ImportError, AttributeError, ValueError):
        return None


class BagReader:
    """Iterate a bag folder (``metadata.yaml`` + ``*_N.mcap``) or a single ``.mcap`` file."""

    def __init__(self, path):
        self.path = pathlib.Path(path)
        if not self.path.exists():
            raise BagReadError("not_found", self.path, None, "no such file or folder")
        self.metadata: dict | None = None
        if self.path.is_dir():
            meta = self.path / "metadata.yaml"
            files: list[pathlib.Path] = []
            if meta.is_file():
                import yaml

                try:
                    doc = yaml.safe_load(meta.read_text(encoding="utf-8")) or {}
                    self.metadata = doc.get("rosbag2_bagfile_information")
                except yaml.YAMLError as exc:
                    raise BagReadError("corrupt", meta, None, f"metadata.yaml is not valid YAML: {exc}")
                if self.metadata:
                    files = [self.path / p for p in self.metadata.get("relative_file_paths", [])]
            if not files:
                files = sorted(self.path.glob("*.mcap"), key=_file_index)
            if not files:
                raise BagReadError("not_found", self.path, None, "folder holds no .mcap file")
            self.files = files
        else:
            self.files = [self.path]
        self.unknown_types: set[str] = set()
        #: Damage met while scanning files without a summary for topics() (reading continues).
        self.scan_errors: list[BagReadError] = []
        self._classes: dict[str, object] = {}
        self._topics: dict[str, TopicInfo] | None = None

    # -- topics -----------------------------------------------------------------------------------

    def topics(self) -> dict[str, TopicInfo]:
        """Topic name -> TopicInfo, from the files' summaries (scanning damaged files)."""
        if self._topics is not None:
            return self._topics
        from .qos import parse_offered_qos

        found: dict[str, TopicInfo] = {}
        counts: dict[str, int] = {}
        counted = True
        for path in self.files:
            if not path.is_file():
                continue
            channels, schemas, stats = self._summary(path)
            if stats is None:
                counted = False
            for cid, ch in channels.items():
                schema = schemas.get(ch.schema_id)
                try:
                    qos = parse_offered_qos(ch.metadata.get("offered_qos_profiles", ""))
                except Exception:  # malformed QoS text must not make the bag unreadable
                    qos = []
                if ch.topic not in found:
                    found[ch.topic] = TopicInfo(
                        ch.topic, schema.name if schema else "", ch.message_encoding, qos,
                        ch.metadata.get("topic_type_hash", ""), None,
                        schema.encoding if schema else "",
                        schema.data.decode("utf-8", "replace") if schema else "")
                if stats is not None:
                    counts[ch.topic] = counts.get(ch.topic, 0) + stats.channel_message_counts.get(cid, 0)
        if counted:
            found = {k: TopicInfo(v.name, v.type_name, v.serialization_format, v.offered_qos_profiles,
                                  v.type_hash, counts.get(k, 0), v.schema_encoding, v.schema_text)
                     for k, v in found.items()}
        self._topics = found
        return found

    def _summary(self, path: pathlib.Path):
        """(channels, schemas, statistics) from the summary, else from a scan of what is readable."""
        from mcap import records as rec
        from mcap.reader import make_reader

        try:
            with open(path, "rb") as f:
                summary = make_reader(f).get_summary()
            if summary is not None and summary.channels:
                return summary.channels, summary.schemas, summary.statistics
        except Exception:
            pass
        channels: dict[int, rec.Channel] = {}
        schemas: dict[int, rec.Schema] = {}
        try:
            for _offset, record in _walk(path, lambda: 0):
                if isinstance(record, rec.Channel):
                    channels[record.id] = record
                elif isinstance(record, rec.Schema):
                    schemas[record.id] = record
        except BagReadError as exc:
            self.scan_errors.append(exc)
        return channels, schemas, None

    # -- messages ---------------------------------------------------------------------------------

    def messages(self, topics: Iterable[str] | None = None, start_time: int | None = None,
                 end_time: int | None = None) -> Iterator[BagMessage]:
        """Messages in file order; raises BagReadError where a file breaks (after its good part)."""
        from mcap import records as rec

        wanted = set(topics) if topics is not None else None
        total = 0
        for path in self.files:
            if not path.is_file():
                raise BagReadError("not_found", path, None,
                                   "file listed in metadata.yaml is missing", total)
            channels: dict[int, tuple[str, str]] = {}
            schemas: dict[int, str] = {}
            count = [total]
            for offset, record in _walk(path, lambda: count[0]):
                if isinstance(record, rec.Message):
                    topic: str | None
                    topic, type_name = channels.get(record.channel_id, (None, ""))
                    if topic is None:
                        raise BagReadError("corrupt", path, offset,
                                           f"message on undeclared channel {record.channel_id}", count[0])
                    if wanted is not None and topic not in wanted:
                        continue
                    if start_time is not None and record.log_time < start_time:
                        continue
                    if end_time is not None and record.log_time > end_time:
                        continue
                    count[0] += 1
                    yield BagMessage(topic, type_name, record.log_time, record.publish_time,
                                     record.sequence, bytes(record.data), path, offset)
                elif isinstance(record, rec.Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, rec.Channel):
                    channels[record.id] = (record.topic, schemas.get(record.schema_id, ""))
            total = count[0]

    def deserialize(self, message: BagMessage):
        """The typed rclpy message, or None when its type is not importable (remembered)."""
        cls = self._classes.get(message.type_name, False)
        if cls is False:
            cls = message_class(message.type_name) if message.type_name else None
            self._classes[message.type_name] = cls
            if cls is None:
                self.unknown_types.add(message.type_name or f"<no schema on {message.topic}>")
        if cls is None:
            return None
        from rclpy.serialization import deserialize_message

        return deserialize_message(message.data, cls)

    def typed_messages(self, topics=None, start_time=None, end_time=None):
        """(BagMessage, typed message or None) pairs."""
        for message in self.messages(topics, start_time, end_time):
            yield message, self.deserialize(message)


def _walk(path: pathlib.Path, messages_read) -> Iterator[tuple[int, McapRecord]]:
    """(offset, record) for every record of one MCAP file, chunks expanded, in file order."""
    from mcap.data_stream import ReadDataStream
    from mcap.opcode import Opcode
    from mcap import records as rec
    from mcap.stream_reader import breakup_chunk

    parsers = {
        Opcode.HEADER: rec.Header.read, Opcode.FOOTER: rec.Footer.read, Opcode.SCHEMA: rec.Schema.read,
        Opcode.CHANNEL: rec.Channel.read, Opcode.CHUNK: rec.Chunk.read,
        Opcode.METADATA: rec.Metadata.read, Opcode.DATA_END: rec.DataEnd.read,
    }
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
        if head != MAGIC:
            raise BagReadError("not_mcap" if len(head) == len(MAGIC) or size == 0 else "truncated",
                               path, 0, "does not start with the MCAP magic bytes", messages_read())
        offset = len(MAGIC)
        while True:
            header = f.read(9)
            if len(header) < 9:
                raise BagReadError("truncated", path, offset,
                                   f"file ends after {size} bytes without a Footer record "
                                   "(recording interrupted or file cut)", messages_read())
            opcode, length = struct.unpack("<BQ", header)
            if opcode == 0 or 0x10 <= opcode < 0x80:
                raise BagReadError("corrupt", path, offset, f"invalid record opcode 0x{opcode:02x}",
                                   messages_read())
            remaining = size - offset - 9
            if length > remaining:
                kind = "truncated" if length < _RECORD_LIMIT else "corrupt"
                raise BagReadError(kind, path, offset,
                                   f"record 0x{opcode:02x} needs {length} bytes, only {remaining} remain",
                                   messages_read())
            body = f.read(length)
            try:
                if opcode == Opcode.MESSAGE:
                    record = rec.Message.read(ReadDataStream(io.BytesIO(body)), length)
                    yield offset, record
                elif opcode == Opcode.CHUNK:
                    chunk = rec.Chunk.read(ReadDataStream(io.BytesIO(body)))
                    inner = breakup_chunk(chunk, validate_crc=True)
                    for record in inner:
                        yield offset, record
                elif opcode in parsers:
                    record = parsers[opcode](ReadDataStream(io.BytesIO(body)))
                    yield offset, record
                    if opcode == Opcode.FOOTER:
                        tail = f.read(len(MAGIC))
                        if tail != MAGIC:
                            raise BagReadError("truncated" if len(tail) < len(MAGIC) else "corrupt",
                                               path, offset + 9 + length,
                                               "missing MCAP magic after the Footer", messages_read())
                        return
            except BagReadError:
                raise
            except GeneratorExit:
                raise
            except Exception as exc:  # zstd/lz4 errors, CRC mismatch, short fields
                raise BagReadError("corrupt", path, offset,
                                   f"record 0x{opcode:02x} of {length} bytes is unreadable: "
                                   f"{type(exc).__name__}: {exc}", messages_read()) from None
            offset += 9 + length
