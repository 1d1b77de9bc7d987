"""Recordings: MCAP files in the ROS 2 profile that `ros2 bag`, Foxglove, `mcap` and `rosbags`
open (no ROS imports; the nodes pass serialized CDR bytes in and out).

Written as rosbag2's MCAP storage writes them: profile `ros2`, one `ros2msg` schema per type
whose text is the type's .msg definition followed by every type it uses (`MSG: pkg/Type`
sections, found in the installed packages' share/ directories), channels with `cdr` payloads
and `offered_qos_profiles` metadata (rosbag2's YAML, so latched topics stay latched on replay),
and a `rosbag2` metadata record at the end. Chunks are written at least every second, so a
recorder killed without warning leaves a file readable up to its last chunk.
"""

from __future__ import annotations

import os
import re
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import CompressionType, Writer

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


def message_definition(type_name: str) -> str:
    """The `ros2msg` schema text of a type (`pkg/msg/Type`): its definition, then each type it
    uses once, depth first, as rosbag2 writes it."""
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
    with its summary and rosbag2 metadata."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream = self.path.open("wb")
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD)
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
        self._writer.add_metadata("rosbag2", {"serialized_metadata": self._metadata()})
        self._writer.finish()
        self._stream.close()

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


def read_recording(path: str | Path, topics: set[str] | None = None,
                   problems: list[str] | None = None) -> Iterator[Recorded]:
    """The messages of a recording in log-time order (ours or any rosbag2-style writer's).

    A file without a summary (a killed recorder) or cut short is read up to its last whole
    record, and the problem goes to `problems` (naming the file); a file that is not MCAP at all
    raises RecordingError naming it. A channel that is not `cdr`, or whose type is not installed
    or is installed with a different definition (its bytes would decode wrongly), is skipped and
    named in `problems`."""
    path = Path(path)
    problems = problems if problems is not None else []
    try:
        stream = path.open("rb")
    except OSError as error:
        raise RecordingError(f"{path}: cannot read: {error.strerror}") from None
    with stream:
        if stream.read(len(MAGIC)) != MAGIC:
            raise RecordingError(f"{path}: not an MCAP file (no MCAP magic at its start)")
        stream.seek(0)
        try:
            reader = make_reader(stream)
            summary = reader.get_summary() if not isinstance(reader, NonSeekingReader) else None
        except (McapError, ValueError, EOFError) as error:
            summary = None
            problems.append(f"{path}: no summary ({error}); reading records in order")
        if summary is None:
            stream.seek(0)
            reader = NonSeekingReader(stream, validate_crcs=True)
        skipped: set[int] = set()
        checked: set[int] = set()
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=summary
                                                                 is not None):
                if channel.id in skipped:
                    continue
                if topics is not None and channel.topic not in topics:
                    continue
                if channel.message_encoding != "cdr" or schema is None:
                    skipped.add(channel.id)
                    problems.append(f"{path}: topic {channel.topic}: encoding "
                                    f"{channel.message_encoding!r} is not cdr; skipped")
                    continue
                if channel.id not in checked:
                    checked.add(channel.id)
                    why = definition_problem(schema.name, schema.data.decode(errors="replace"))
                    if why is not None:
                        skipped.add(channel.id)
                        problems.append(f"{path}: topic {channel.topic}: {why}; skipped")
                        continue
                qos = None
                if channel.metadata.get("offered_qos_profiles"):
                    try:
                        qos = Qos.from_yaml(channel.metadata["offered_qos_profiles"])
                    except RecordingError as error:
                        problems.append(f"{path}: topic {channel.topic}: {error}")
                yield Recorded(channel.topic, schema.name, message.data, message.log_time, qos)
        except (McapError, ValueError, EOFError, KeyError) as error:
            problems.append(f"{path}: unreadable after this point ({type(error).__name__}: "
                            f"{error}); the messages before it were read")
        if topics is not None and summary is not None:
            known = {c.topic for c in summary.channels.values()}
            for topic in sorted(topics - known):
                problems.append(f"{path}: topic {topic} is not in the recording")


def summary_line(path: str | Path) -> str:
    """`FILE: N messages: topic xK, ...` of a recording."""
    counts: Counter[str] = Counter(m.topic for m in read_recording(path))
    listed = ", ".join(f"{topic} x{count}" for topic, count in sorted(counts.items()))
    return f"{path}: {sum(counts.values())} messages: {listed}"
