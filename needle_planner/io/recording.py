"""Recordings: MCAP files in the ROS 2 profile that `ros2 bag`, Foxglove, `mcap` and `rosbags`
open (no ROS imports; the nodes pass serialized CDR bytes in and out).

Written as rosbag2's MCAP storage writes them: profile `ros2`, one `ros2msg` schema per type
whose text is the type's .msg definition followed by every type it uses (`MSG: pkg/Type`
sections, found in the installed packages' share/ directories), channels with `cdr` payloads
and `offered_qos_profiles` metadata (rosbag2's YAML, so latched topics stay latched on replay),
and a `rosbag2` metadata record at the end, with every CRC MCAP has. Chunks are written at
least every second, so a recorder killed without warning leaves a file readable up to its last
chunk.

Read back whole and checked before any message is used (`read_recording`): every record walked
with mcap's record classes, every CRC the file carries compared, any damage a RecordingError
naming the file, the byte and what is wrong.
"""

from __future__ import annotations

import functools
import io
import os
import re
import struct
import tempfile
import time
import zlib
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import yaml
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import CompressionType, Writer

from needle_planner import __version__
from needle_planner.model.files import FileTooLarge, NotARegularFile, read_regular_file

PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
}
SEPARATOR = "=" * 80
MAGIC = b"\x89MCAP0\r\n"
FLUSH_PERIOD = 1.0  # s, the longest a message waits in memory before it reaches the file


class RecordingError(ValueError):
    """A recording that cannot be read or written; the message names the file and topic."""


def _share_dirs() -> list[Path]:
    prefixes = os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
    return [Path(p) / "share" for p in prefixes if p]


def _definition_text(type_name: str) -> str:
    package, _, name = type_name.partition("/msg/")
    for share in _share_dirs():
        path = share / package / "msg" / f"{name}.msg"
        if path.is_file():
            return path.read_text()
    raise RecordingError(f"{type_name}: no .msg definition in any AMENT_PREFIX_PATH share/")


def _base_type(field_type: str) -> str:
    """A field's type without array brackets or a string bound (`Point[<=3]` -> `Point`)."""
    return re.sub(r"<=\d+$", "", re.sub(r"\[[^\]]*\]$", "", field_type))


def _qualified(base: str, package: str) -> str:
    """A non-primitive base type with its package: bare names are of the same package, except
    `Header`, which is std_msgs'."""
    if "/" in base:
        return base
    return "std_msgs/Header" if base == "Header" else f"{package}/{base}"


def _used_types(text: str, package: str) -> list[str]:
    used = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        field_type = _base_type(line.split()[0])
        if field_type in PRIMITIVES:
            continue  # constants are primitive too
        field_type = _qualified(field_type, package)
        pkg, name = field_type.split("/")[0], field_type.split("/")[-1]
        used.append(f"{pkg}/msg/{name}")
    return used


@functools.lru_cache(maxsize=256)
def message_definition(type_name: str) -> str:
    """The `ros2msg` schema text of a type (`pkg/msg/Type`): its definition, then each type it
    uses once, depth first, as rosbag2 writes it (read once per process: the installed
    packages do not change under a running tool)."""
    text = _definition_text(type_name)
    parts, seen = [text.rstrip("\n")], {type_name}
    pending = _used_types(text, type_name.split("/")[0])
    while pending:
        used = pending.pop(0)
        if used in seen:
            continue
        seen.add(used)
        used_text = _definition_text(used)
        package, _, name = used.partition("/msg/")
        parts.append(f"{SEPARATOR}\nMSG: {package}/{name}\n{used_text.rstrip(chr(10))}")
        pending[:0] = _used_types(used_text, package)
    return "\n".join(parts) + "\n"


@dataclass(frozen=True)
class Qos:
    """The QoS a topic was offered with: reliable or best effort, latched or volatile."""

    depth: int = 10
    reliable: bool = True
    transient_local: bool = False

    def to_yaml(self) -> str:
        """rosbag2's offered_qos_profiles YAML (one profile)."""
        never = {"sec": 2147483647, "nsec": 4294967295}
        return yaml.safe_dump([{
            "history": 1,  # keep last
            "depth": self.depth,
            "reliability": 1 if self.reliable else 2,
            "durability": 1 if self.transient_local else 2,
            "deadline": never,
            "lifespan": never,
            "liveliness": 1,
            "liveliness_lease_duration": never,
            "avoid_ros_namespace_conventions": False,
        }], sort_keys=False)

    @staticmethod
    @functools.lru_cache(maxsize=256)  # a recording repeats a few profiles on every channel
    def from_yaml(text: str) -> Qos:
        """The first profile of an offered_qos_profiles YAML; RecordingError when unreadable."""
        try:
            profiles = yaml.safe_load(text)
            first = profiles[0]
            return Qos(int(first.get("depth") or 10) or 10, int(first["reliability"]) != 2,
                       int(first["durability"]) == 1)
        except (yaml.YAMLError, KeyError, IndexError, TypeError, ValueError) as error:
            raise RecordingError(f"offered_qos_profiles: not readable ({error})") from None


class RecordingWriter:
    """Writes one MCAP recording; `close()` (also on SIGINT/SIGTERM via the caller) finishes it
    with its summary and rosbag2 metadata. Every CRC MCAP has is written: the chunks', the data
    section's and the summary's.

    In place (the recorder's way), the file grows at `path` as messages come, so a recorder
    killed without warning leaves it readable up to its last chunk. With `replace_on_close`,
    it is written to a temporary file in the same directory and renamed onto `path` only when
    closed: `path` then holds a whole recording or what it held before, and `discard()` (on an
    error) removes the temporary file."""

    def __init__(self, path: str | Path, *, replace_on_close: bool = False) -> None:
        self.path = Path(path)
        if self.path.exists() and not self.path.is_file():
            raise RecordingError(f"{self.path}: not a regular file; give a file to write to")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if replace_on_close:
                fd, name = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.",
                                            suffix=".partial")
                self._writing = Path(name)
                self._stream = os.fdopen(fd, "wb")
            else:
                self._writing = self.path
                self._stream = self.path.open("wb")
        except OSError as error:
            raise RecordingError(f"{self.path}: cannot write: {error.strerror}") from None
        self._replace = replace_on_close
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD,
                              enable_data_crcs=True)
        self._writer.start(profile="ros2", library="needle-record")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str, Qos]] = {}
        self.counts: Counter[str] = Counter()
        self._first = self._last = None
        self._flushed = time.monotonic()
        self.closed = False

    def add_topic(self, topic: str, type_name: str, qos: Qos) -> None:
        if topic in self._channels:
            return
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                type_name, "ros2msg", message_definition(type_name).encode())
        channel = self._writer.register_channel(
            topic, "cdr", self._schemas[type_name], {"offered_qos_profiles": qos.to_yaml()})
        self._channels[topic] = (channel, type_name, qos)

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None):
        channel = self._channels[topic][0]
        self._writer.add_message(channel, log_time_ns, bytes(data),
                                 publish_time_ns if publish_time_ns is not None else log_time_ns,
                                 self.counts[topic])
        self.counts[topic] += 1
        self._first = log_time_ns if self._first is None else min(self._first, log_time_ns)
        self._last = log_time_ns if self._last is None else max(self._last, log_time_ns)
        self.flush_if_due()

    def flush_if_due(self) -> None:
        if time.monotonic() - self._flushed >= FLUSH_PERIOD:
            self._writer.flush()
            self._flushed = time.monotonic()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            # What made the file; the plans in it name their calibration (Plan.calibration_id).
            self._writer.add_metadata("needle_suite", {"software_version": __version__})
            self._writer.add_metadata("rosbag2", {"serialized_metadata": self._metadata()})
            self._writer.finish()
            if self._replace:
                self._stream.flush()
                os.fsync(self._stream.fileno())
            self._stream.close()
            if self._replace:
                os.replace(self._writing, self.path)
        except OSError as error:
            self._stream.close()
            if self._replace:
                self._writing.unlink(missing_ok=True)
            raise RecordingError(f"{self.path}: cannot write: {error.strerror}") from None

    def discard(self) -> None:
        """Stop without a recording: with `replace_on_close`, the temporary file is removed and
        `path` left as it was; in place, the file is left as far as it was written."""
        if self.closed:
            return
        self.closed = True
        self._stream.close()
        if self._replace:
            self._writing.unlink(missing_ok=True)

    def _metadata(self) -> str:
        start = self._first or 0
        topics = [
            {"topic_metadata": {"name": topic, "type": type_name, "serialization_format": "cdr",
                                "offered_qos_profiles": qos.to_yaml()},
             "message_count": self.counts[topic]}
            for topic, (_, type_name, qos) in self._channels.items()
        ]
        return yaml.safe_dump({"rosbag2_bagfile_information": {
            "version": 8,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": (self._last or start) - start},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(self.counts.values()),
            "topics_with_message_count": topics,
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.path.name],
            "files": [],
            "custom_data": {},
            "ros_distro": "jazzy",
        }}, sort_keys=False)


def _sections(definition: str, package: str) -> dict[str, tuple[str, ...]]:
    """A ros2msg schema's sections (main one under ""), each as its field lines in one form: no
    comments, blank lines or spacing differences, field types qualified with their package;
    constants and field defaults dropped (they do not reach the wire): what decoding depends
    on."""
    sections, name, here = {"": []}, "", package
    for raw in definition.splitlines():
        if raw.startswith("====="):
            continue
        if raw.startswith("MSG: "):
            name = raw[5:].strip().replace("/msg/", "/")
            here = name.split("/")[0]
            sections[name] = []
            continue
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if "=" in line:  # a constant (type NAME=value): not on the wire
            continue
        field_type, field = line.split()[:2]
        base = _base_type(field_type)
        if base not in PRIMITIVES:
            field_type = _qualified(base, here) + field_type[len(base):]
        sections[name].append(f"{field_type.replace('/msg/', '/')} {field}")
    return {key: tuple(lines) for key, lines in sections.items()}


def definition_problem(type_name: str, recorded: str) -> str | None:
    """Why messages recorded with schema text `recorded` cannot be played as the installed
    `type_name` (not installed, or defined differently), or None when they can."""
    try:
        installed = _sections(message_definition(type_name), type_name.split("/")[0])
    except RecordingError as error:
        return str(error)
    found = _sections(recorded, type_name.split("/")[0])
    names = [key for key in installed if key in found]
    short = type_name.replace("/msg/", "/")
    differing = [key or short for key in names if installed[key] != found[key]]
    if differing:
        return (f"recorded with a definition of {', '.join(differing)} that differs from the "
                "installed one")
    return None


@dataclass(frozen=True)
class Recorded:
    """One recorded message: topic, type (`pkg/msg/Type`), CDR bytes, log time (ns), and the
    QoS it was recorded with (None when the file does not say)."""

    topic: str
    type_name: str
    data: bytes
    log_time_ns: int
    qos: Qos | None


# Record opcodes and how each record's body is parsed (mcap's record classes).
_PARSERS = {
    Opcode.HEADER: Header.read, Opcode.FOOTER: Footer.read, Opcode.SCHEMA: Schema.read,
    Opcode.CHANNEL: Channel.read, Opcode.CHUNK: Chunk.read, Opcode.DATA_END: DataEnd.read,
    Opcode.STATISTICS: Statistics.read, Opcode.MESSAGE_INDEX: MessageIndex.read,
    Opcode.CHUNK_INDEX: ChunkIndex.read, Opcode.ATTACHMENT: Attachment.read,
    Opcode.ATTACHMENT_INDEX: AttachmentIndex.read, Opcode.METADATA: Metadata.read,
    Opcode.METADATA_INDEX: MetadataIndex.read, Opcode.SUMMARY_OFFSET: SummaryOffset.read,
}
_IN_CHUNKS = {Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE}  # what a chunk may hold
_PREFIX = struct.Struct("<BQ")  # a record's opcode and body length
_FOOTER_SIZE = _PREFIX.size + 8 + 8 + 4
CHUNK_LIMIT = 256 << 20  # bytes a chunk may hold decompressed: more is damage, not data
# Bytes of a file, and of its messages decompressed, a reader takes into memory at most: a
# session of hours is tens of MB; a small file must not expand into all of the memory.
READ_LIMIT = 1 << 30


class _CutShort(Exception):
    """A record runs past the end of the data it is in."""

    def __init__(self, offset: int) -> None:
        super().__init__(offset)
        self.offset = offset


def _read_regular_file(path: Path) -> bytes:
    """The bytes of a regular file of at most READ_LIMIT; RecordingError naming it otherwise
    (model.files: a FIFO is refused, not waited on)."""
    try:
        return read_regular_file(path, READ_LIMIT)
    except NotARegularFile as error:
        raise RecordingError(f"{path}: not a regular file ({error.kind})") from None
    except FileTooLarge:
        raise RecordingError(f"{path}: larger than the {READ_LIMIT >> 20} MiB a recording may "
                             "be to be read here") from None
    except OSError as error:
        raise RecordingError(f"{path}: cannot read: {error.strerror or error}") from None


def _records(data: memoryview, start: int) -> Iterator[tuple[int, int, memoryview]]:
    """(offset, opcode, body) of each record from `start` to the end of `data`; _CutShort at
    the offset of a record that runs past it."""
    offset = start
    while offset < len(data):
        if len(data) - offset < _PREFIX.size:
            raise _CutShort(offset)
        opcode, length = _PREFIX.unpack_from(data, offset)
        body = offset + _PREFIX.size
        if length > len(data) - body:
            raise _CutShort(offset)
        yield offset, opcode, data[body: body + length]
        offset = body + length


def _parse(opcode: int, body: memoryview):
    """A record from its body, which it must fill: bytes left over are where a damaged length
    swallowed the records after it."""
    stream = ReadDataStream(io.BytesIO(body))
    record = Message.read(stream, len(body)) if opcode == Opcode.MESSAGE else \
        _PARSERS[opcode](stream)
    if stream.count != len(body):
        raise ValueError(f"{len(body) - stream.count} bytes after its fields")
    return record


class _Contents:
    """What a walk through a recording found: schemas, channels, messages (channel id, record)
    in file order, and where it stopped early when it did (a file without its footer)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.messages: list[Message] = []
        self.statistics: Statistics | None = None
        self.cut_at: int | None = None
        self.decompressed = 0  # bytes of chunk contents so far

    def damaged(self, what: str, at: int | None = None) -> RecordingError:
        where = f" at byte {at}" if at is not None else ""
        return RecordingError(f"{self.path}: damaged{where}: {what}")

    def add(self, record, at: int, name: str) -> None:
        """A schema, channel or message record, found at byte `at`."""
        if isinstance(record, Message):
            if record.channel_id not in self.channels:
                raise self.damaged(f"a message of channel {record.channel_id}, which no "
                                   "channel record defines before it", at)
            self.messages.append(record)
            return
        known = self.schemas if isinstance(record, Schema) else self.channels
        if isinstance(record, Channel) and record.schema_id not in (0, *self.schemas):
            raise self.damaged(f"channel {record.topic!r} names schema {record.schema_id}, "
                               "which no schema record defines before it", at)
        if known.setdefault(record.id, record) != record:
            raise self.damaged(f"{name} {record.id} is defined twice, differently", at)

    def chunk(self, chunk: Chunk, at: int) -> None:
        """The records of a chunk, decompressed within its stated size and CRC-checked."""
        if chunk.uncompressed_size > CHUNK_LIMIT:
            raise self.damaged(f"a chunk claims {chunk.uncompressed_size} bytes decompressed "
                               f"(more than {CHUNK_LIMIT})", at)
        self.decompressed += chunk.uncompressed_size
        if self.decompressed > READ_LIMIT:
            raise RecordingError(f"{self.path}: its chunks hold more than the "
                                 f"{READ_LIMIT >> 20} MiB a recording may hold decompressed to "
                                 "be read here")
        try:
            if chunk.compression == "zstd":
                # A frame that states its size is decompressed into that much memory.
                stated = zstandard.frame_content_size(chunk.data)
                if stated not in (-1, chunk.uncompressed_size):
                    raise self.damaged(f"a chunk's zstd frame holds {stated} bytes, the chunk "
                                       f"says {chunk.uncompressed_size}", at)
                data = zstandard.ZstdDecompressor().decompress(
                    chunk.data, max_output_size=chunk.uncompressed_size)
            elif chunk.compression == "":
                data = chunk.data
            else:
                raise self.damaged(f"a chunk with compression {chunk.compression!r} (readable "
                                   "here: zstd or none)", at)
        except zstandard.ZstdError as error:
            raise self.damaged(f"a chunk does not decompress (zstd: {error})", at) from None
        if len(data) != chunk.uncompressed_size:
            raise self.damaged(f"a chunk decompresses to {len(data)} bytes, it says "
                               f"{chunk.uncompressed_size}", at)
        if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
            raise self.damaged("a chunk's CRC does not match its contents", at)
        try:
            for inner_at, opcode, body in _records(memoryview(data), 0):
                if opcode not in _IN_CHUNKS:
                    raise self.damaged(f"a chunk holds a record of opcode 0x{opcode:02x} at "
                                       f"byte {inner_at} of its contents", at)
                self.add(self._parsed(opcode, body, at), at, Opcode(opcode).name.lower())
        except _CutShort as cut:
            raise self.damaged(f"a record at byte {cut.offset} of a chunk's contents runs past "
                               "the chunk's end", at) from None

    def _parsed(self, opcode: int, body: memoryview, at: int):
        try:
            return _parse(opcode, body)
        except (McapError, struct.error, ValueError, OverflowError) as error:
            raise self.damaged(f"a malformed {Opcode(opcode).name.lower()} record "
                               f"({type(error).__name__}: {error})", at) from None

    def walk(self, data: bytes) -> None:
        """Every record of a whole file: the data section (CRC-checked when the file carries
        its CRC), then the summary (the same), the footer and the end magic. A file without the
        end magic (a recorder stopped without finishing it, or cut short) is read up to its
        last whole record (`cut_at`); in a finished file, that is damage."""
        view = memoryview(data)
        finished = len(data) > len(MAGIC) and data.endswith(MAGIC)
        data_crc, in_data, seen_header = zlib.crc32(MAGIC), True, False
        try:
            for at, opcode, body in _records(view, len(MAGIC)):
                if not seen_header and opcode != Opcode.HEADER:
                    raise self.damaged("the first record is not the MCAP header", at)
                if opcode not in _PARSERS and opcode != Opcode.MESSAGE:
                    raise self.damaged(f"a record of unknown opcode 0x{opcode:02x}", at)
                name = Opcode(opcode).name.lower()
                if opcode == Opcode.DATA_END and in_data:
                    in_data = False
                    stated = self._parsed(opcode, body, at).data_section_crc
                    if stated != 0 and stated != data_crc:
                        raise self.damaged("the data section's CRC does not match its contents")
                    continue
                if in_data:
                    data_crc = zlib.crc32(view[at: at + _PREFIX.size + len(body)], data_crc)
                record = self._parsed(opcode, body, at)
                if opcode == Opcode.HEADER:
                    if seen_header:
                        raise self.damaged("a second MCAP header", at)
                    seen_header = True
                elif opcode in _IN_CHUNKS:
                    self.add(record, at, name)
                elif opcode == Opcode.CHUNK:
                    self.chunk(record, at)
                elif opcode == Opcode.STATISTICS:
                    self.statistics = record
                elif opcode == Opcode.FOOTER:
                    if in_data:
                        raise self.damaged("the footer comes before the data end record", at)
                    self._footer(record, at, data)
                    return
        except _CutShort as cut:
            if finished or not seen_header:
                what = "a record" if seen_header else "the MCAP header"
                raise self.damaged(f"{what} runs past the end of the file "
                                   f"({len(data)} bytes)", cut.offset) from None
            self.cut_at = cut.offset
            return
        if finished or not seen_header:
            raise self.damaged("the file ends without its footer" if seen_header
                               else "the file ends before the MCAP header", len(data))
        self.cut_at = len(data)

    def _footer(self, footer: Footer, at: int, data: bytes) -> None:
        end = at + _FOOTER_SIZE
        if data[end:] != MAGIC:
            raise self.damaged("the footer is not followed by the MCAP end magic and the end "
                               "of the file", at)
        if footer.summary_crc != 0:
            start = footer.summary_start or at
            if not at >= start >= len(MAGIC):
                raise self.damaged(f"the footer places the summary at byte "
                                   f"{footer.summary_start}", at)
            if zlib.crc32(memoryview(data)[start: end - 4]) != footer.summary_crc:
                raise self.damaged("the summary's CRC does not match its contents", start)
        if self.statistics is not None and self.statistics.message_count != len(self.messages):
            raise self.damaged(f"the summary counts {self.statistics.message_count} messages, "
                               f"the file holds {len(self.messages)}")


def read_recording(path: str | Path, topics: set[str] | None = None,
                   problems: list[str] | None = None) -> list[Recorded]:
    """The messages of a recording in log-time order (ours or any rosbag2-style writer's).

    The whole file is read and checked before any message is returned: the chunks' CRCs, the
    data section's and the summary's when the file has them, the message count the summary
    states, and every record's structure. Damage of any kind, a file that is not a regular
    file, is empty or is not MCAP raises RecordingError naming the file and what is wrong.

    A file without its footer (a recorder stopped without finishing it, or a file cut short) is
    read up to its last whole record, and that goes to `problems` (naming the file): every
    message returned is as recorded, the ones after the cut are missing. A channel that is not
    `cdr`, or whose type is not installed or is installed with a different definition (its bytes
    would decode wrongly), is skipped and named in `problems`."""
    path = Path(path)
    problems = problems if problems is not None else []
    data = _read_regular_file(path)
    if not data:
        raise RecordingError(f"{path}: empty file (0 bytes)")
    if not data.startswith(MAGIC):
        raise RecordingError(f"{path}: not an MCAP file (no MCAP magic at its start)")
    if len(data) == len(MAGIC):
        raise RecordingError(f"{path}: holds only the MCAP magic (8 bytes): no header, nothing "
                             "recorded")
    contents = _Contents(path)
    contents.walk(data)
    if contents.cut_at is not None:
        problems.append(f"{path}: ends at byte {contents.cut_at} of {len(data)} without its "
                        "footer (a recorder stopped without finishing it, or the file was cut "
                        f"short); the {len(contents.messages)} messages before were read")
    result: list[Recorded] = []
    usable: dict[int, Qos | None] = {}  # channel id -> its QoS, for the channels played
    for channel_id, channel in sorted(contents.channels.items()):
        if topics is not None and channel.topic not in topics:
            continue
        schema = contents.schemas.get(channel.schema_id)
        if channel.message_encoding != "cdr" or schema is None:
            problems.append(f"{path}: topic {channel.topic}: encoding "
                            f"{channel.message_encoding!r} is not cdr; skipped")
            continue
        why = definition_problem(schema.name, schema.data.decode(errors="replace"))
        if why is not None:
            problems.append(f"{path}: topic {channel.topic}: {why}; skipped")
            continue
        qos = None
        if channel.metadata.get("offered_qos_profiles"):
            try:
                qos = Qos.from_yaml(channel.metadata["offered_qos_profiles"])
            except RecordingError as error:
                problems.append(f"{path}: topic {channel.topic}: {error}")
        usable[channel_id] = qos
    for message in sorted(contents.messages, key=lambda m: m.log_time):
        if message.channel_id in usable:
            channel = contents.channels[message.channel_id]
            result.append(Recorded(channel.topic, contents.schemas[channel.schema_id].name,
                                   message.data, message.log_time, usable[message.channel_id]))
    if topics is not None:
        known = {c.topic for c in contents.channels.values()}
        where = "the recording" if contents.cut_at is None else "the part of the recording read"
        for topic in sorted(topics - known):
            problems.append(f"{path}: topic {topic} is not in {where}")
    return result


def summary_line(path: str | Path) -> str:
    """`FILE: N messages: topic xK, ...` of a recording."""
    counts: Counter[str] = Counter(m.topic for m in read_recording(path))
    listed = ", ".join(f"{topic} x{count}" for topic, count in sorted(counts.items()))
    return f"{path}: {sum(counts.values())} messages: {listed}"
