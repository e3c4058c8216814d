"""rosbag2 bags in MCAP storage: written from raw CDR, read back with mcap-ros2-support.

The folder layout, schemas and metadata follow what ``ros2 bag record -s mcap``
writes in Jazzy, so ``ros2 bag info/play``, the ``rosbags`` library and
``mcap`` tools open our bags:

- ``<bag>/metadata.yaml`` (rosbag2 metadata version 9) and ``<bag>/<bag>_0.mcap``.
- MCAP profile ``ros2``; one schema per type, named ``pkg/msg/Type``, encoding
  ``ros2msg``: the type's installed ``.msg`` text followed by every nested type's
  text, each after a ``====...====`` line and ``MSG: pkg/Type`` (rosbag2's
  ``MessageDefinitionCache``: dependencies in sorted order, depth first, each once).
- one channel per topic, message encoding ``cdr``, metadata ``offered_qos_profiles``
  (the publishers' QoS as a YAML list, v9 names such as ``best_effort``) and
  ``topic_type_hash``.
- chunked (rosbag2's default 768 KiB), with chunk and summary CRCs (rosbag2
  turns chunk CRCs off by default; we keep them so a damaged bag says so), a
  summary with statistics and indexes, a ``rosbag2`` metadata record.

What a killed recorder leaves: :meth:`BagWriter.close` writes the summary,
footer and ``metadata.yaml``. Without it (SIGKILL, power loss) the ``.mcap`` has
every chunk that was completed and flushed, but no footer and no
``metadata.yaml``: ``rosbags`` and seeking MCAP readers refuse it,
``read_bag(..., truncated_ok=True)`` reads its complete chunks, and
:func:`recover_bag` rewrites it into a complete bag (like ``ros2 bag reindex``).

Durability: a chunk closes when it reaches ``chunk_size`` or, with
``chunk_max_s``, when its first message is that old (:meth:`BagWriter.close_chunk_if_due`),
so a kill loses at most that much. With ``fsync`` each closed chunk and
``metadata.yaml`` are on the disk, not only in the page cache, before they
count. :attr:`BagWriter.committed` counts the messages of closed chunks only:
what a reader will find. A write that fails (a full disk) leaves the writer
``failed``; :meth:`BagWriter.abort` cuts the file back to its last closed chunk
and ends it there (:func:`recover_bag` in place). ``reserve_bytes`` keeps a
file of that size in the folder, deleted to make room for that ending.
"""
from __future__ import annotations

import io
import os
import re
import shutil
import struct
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import NamedTuple

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory

PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
STORAGE_ID = 'mcap'
METADATA_FILE = 'metadata.yaml'
METADATA_VERSION = 9          # Jazzy's rosbag2 writes 9; rosbags reads up to 9
ROS_DISTRO = 'jazzy'
DEFAULT_CHUNK_SIZE = 768 * 1024   # rosbag2 / mcap C++ default
DEFINITION_SEPARATOR = '=' * 80 + '\n'
COMPRESSIONS = ('none', 'lz4', 'zstd')
NO_MESSAGES_START_NS = 2**63 - 1  # rosbag2's starting_time of an empty bag
LIBRARY = f'robo_teleop recorder; {LIBRARY_IDENTIFIER}'
TRUNCATED_SUFFIX = '.truncated'
RESERVE_FILE = '.reserve'
#: mcap's own size trigger is off (BagWriter closes its chunks): a size it never reaches.
_NO_MCAP_CHUNKING = 2**62
#: A message record's bytes besides its data (opcode, length, channel, sequence, 2 times).
_MESSAGE_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8

_MAGIC = b'\x89MCAP0\r\n'
_FOOTER_RECORD_SIZE = 1 + 8 + 20
_RECORD_HEADER = struct.Struct('<BQ')
# rosbag2's regexes: a package-qualified type name, and the type at the start of a .msg line.
_TYPE_NAME = re.compile(r'^([a-zA-Z][a-zA-Z0-9_]*)/(?:(msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$')
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string'))
_MAX_DEPTH = 50


# -- message definitions --------------------------------------------------------------------

def _prefixes() -> list[Path]:
    """Ament prefixes to search: AMENT_PREFIX_PATH, then this Python's prefix (the venv)."""
    env = os.environ.get('AMENT_PREFIX_PATH', '')
    prefixes = [Path(p) for p in env.split(os.pathsep) if p]
    if Path(sys.prefix) not in prefixes:
        prefixes.append(Path(sys.prefix))
    return prefixes


def _msg_text(type_name: str) -> str:
    match = _TYPE_NAME.match(type_name)
    if match is None:
        raise ValueError(f'type_name {type_name!r} is not of the form pkg/msg/Type')
    package, namespace, name = match.group(1), match.group(2) or 'msg', match.group(3)
    for prefix in _prefixes():
        path = prefix / 'share' / package / namespace / f'{name}.msg'
        if path.is_file():
            return path.read_text()
    raise ValueError(f'type_name {type_name!r}: no {package}/{namespace}/{name}.msg under '
                     f'share/ of {", ".join(map(str, _prefixes()))}')


def _dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for field_type in _FIELD_TYPE.findall(text):
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(deps)


def message_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text of ``type_name``, its dependencies appended as rosbag2 does.

    ``type_name`` is ``pkg/msg/Type`` (or ``pkg/Type``); the ``.msg`` files are read
    from ``share/<pkg>/msg/`` of the ament prefixes (AMENT_PREFIX_PATH, then the venv).

    >>> text = message_definition('geometry_msgs/msg/PointStamped')
    >>> [line for line in text.splitlines() if line.startswith('MSG: ')]
    ['MSG: geometry_msgs/Point', 'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    """
    seen: set[str] = set()

    def with_dependencies(name: str, depth: int) -> str:
        if depth <= 0:
            raise ValueError(f'type_name {type_name!r}: nesting deeper than {_MAX_DEPTH}')
        text = _msg_text(name)
        result = text
        for dep in _dependencies(text, name.split('/')[0]):
            if dep not in seen:
                seen.add(dep)
                result += f'\n{DEFINITION_SEPARATOR}MSG: {dep}\n' + with_dependencies(
                    dep, depth - 1)
        return result

    return with_dependencies(type_name, _MAX_DEPTH)


# -- QoS ------------------------------------------------------------------------------------

def _policy_name(policy) -> str:
    return policy.name.lower() if hasattr(policy, 'name') else str(policy).lower()


def _duration(duration) -> dict[str, int]:
    ns = int(duration.nanoseconds)
    return {'sec': ns // 10**9, 'nsec': ns % 10**9}


def qos_to_dict(profile) -> dict:
    """An rclpy ``QoSProfile`` as rosbag2 (metadata v9) writes it: policy names, sec/nsec.

    Infinite durations come out as rmw's ``{sec: 9223372036, nsec: 854775807}``.
    """
    return {
        'history': _policy_name(profile.history),
        'depth': int(profile.depth),
        'reliability': _policy_name(profile.reliability),
        'durability': _policy_name(profile.durability),
        'deadline': _duration(profile.deadline),
        'lifespan': _duration(profile.lifespan),
        'liveliness': _policy_name(profile.liveliness),
        'liveliness_lease_duration': _duration(profile.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
    }


def qos_profiles_to_yaml(profiles: Sequence[dict]) -> str:
    """The channel's ``offered_qos_profiles`` string: a YAML list, as yaml-cpp dumps it.

    >>> qos_profiles_to_yaml([])
    '[]'
    """
    if not profiles:
        return '[]'
    return yaml.safe_dump(list(profiles), default_flow_style=False, sort_keys=False).rstrip('\n')


class _Rosbag2Dumper(yaml.SafeDumper):
    """Indents sequences under their key, as rosbag2's metadata.yaml does."""

    def increase_indent(self, flow: bool = False, indentless: bool = False):
        return super().increase_indent(flow, False)


# -- writing --------------------------------------------------------------------------------

class _Topic(NamedTuple):
    name: str
    type_name: str
    offered_qos_profiles: list[dict]
    type_hash: str


class BagWriter:
    """A rosbag2 bag folder being written (MCAP storage, one file).

    ``folder`` must not exist or be an empty folder (like rosbag2, we never
    overwrite a bag). ``compression``: 'none' (rosbag2's default), 'lz4' or 'zstd'
    chunk compression ('zstd' needs the ``zstandard`` module for mcap's writer).
    The file is ``<folder name>_0.mcap`` unless ``file_name`` says otherwise.
    Not thread-safe: call it from one thread (the recorder's executor).

    >>> import tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp()) / 'demo'
    >>> with BagWriter(folder) as bag:
    ...     ch = bag.add_topic('/chatter', 'std_msgs/msg/String')
    ...     bag.write(ch, b'\\x00\\x01\\x00\\x00\\x03\\x00\\x00\\x00hi\\x00', 1_000_000_000)
    >>> sorted(p.name for p in folder.iterdir())
    ['demo_0.mcap', 'metadata.yaml']
    >>> [(m.topic, m.msg.data, m.log_time_ns) for m in read_bag(folder)]
    [('/chatter', 'hi', 1000000000)]
    """

    def __init__(self, folder: str | Path, *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression: str = 'none', file_name: str | None = None,
                 chunk_max_s: float | None = None, fsync: bool = False,
                 reserve_bytes: int = 0) -> None:
        self.folder = Path(folder)
        if compression not in COMPRESSIONS:
            raise ValueError(f'compression must be one of {list(COMPRESSIONS)}, '
                             f'got {compression!r}')
        if not isinstance(chunk_size, int) or chunk_size < 1:
            raise ValueError(f'chunk_size must be a positive number of bytes, got {chunk_size!r}')
        if chunk_max_s is not None and not chunk_max_s > 0:
            raise ValueError(f'chunk_max_s must be > 0 s, got {chunk_max_s!r}')
        if compression == 'zstd':
            try:
                import zstandard  # noqa: F401  (mcap's writer compresses with it)
            except ImportError:
                raise ValueError("compression 'zstd' needs the zstandard module "
                                 "(pip install zstandard); use 'lz4' or 'none'") from None
        _make_bag_folder(self.folder)
        self.path = self.folder / (file_name or f'{self.folder.name}_0.mcap')
        try:
            self._file = open(self.path, 'xb')
        except OSError as exc:
            raise ValueError(f'cannot create {self.path}: {exc.strerror}') from None
        self.compression = compression
        self.chunk_size, self.chunk_max_s, self.fsync = chunk_size, chunk_max_s, fsync
        self._writer = Writer(
            self._file, chunk_size=_NO_MCAP_CHUNKING,
            compression=CompressionType[compression.upper()],
            enable_crcs=True, enable_data_crcs=False)
        self._schemas: dict[str, int] = {}
        self._topics: dict[int, _Topic] = {}
        self._channels: dict[str, int] = {}
        self.counts: dict[int, int] = {}        # messages given to write()
        self.committed: dict[int, int] = {}     # of those, in closed chunks: in the file
        self._chunk_bytes = 0
        self._chunk_opened: float | None = None  # monotonic s of the open chunk's first message
        self._start_ns = NO_MESSAGES_START_NS
        self._end_ns = 0
        self._bytes_written = 0
        self.closed = False
        self.failed: BaseException | None = None
        self._reserve = self.folder / RESERVE_FILE
        try:
            self._writer.start(profile=PROFILE, library=LIBRARY)
            self._file.flush()
            self._good_end = self._file.tell()     # the end of the last complete record
            if reserve_bytes:
                with open(self._reserve, 'wb') as f:
                    f.write(b'\0' * reserve_bytes)
            if fsync:
                os.fsync(self._file.fileno())
                _fsync_dir(self.folder)
        except OSError as exc:
            self._file.close()
            raise ValueError(f'cannot write {self.path}: {exc.strerror}') from None

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def add_topic(self, topic: str, type_name: str, *,
                  offered_qos_profiles: Sequence[dict] = (), type_hash: str = '',
                  definition: str | None = None) -> int:
        """Register ``topic`` of ``type_name`` ('pkg/msg/Type'); the channel id for :meth:`write`.

        ``offered_qos_profiles``: the publishers' QoS as :func:`qos_to_dict` gives
        them. ``definition``: schema text (default: :func:`message_definition`).
        """
        if topic in self._channels:
            raise ValueError(f'topic {topic!r} is already in the bag')
        if not topic.startswith('/'):
            raise ValueError(f'topic must be a fully qualified name, got {topic!r}')
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            text = message_definition(type_name) if definition is None else definition
            schema_id = self._writer.register_schema(
                name=type_name, encoding=SCHEMA_ENCODING, data=text.encode())
            self._schemas[type_name] = schema_id
        profiles = [dict(p) for p in offered_qos_profiles]
        channel_id = self._writer.register_channel(
            topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=schema_id,
            metadata={'offered_qos_profiles': qos_profiles_to_yaml(profiles),
                      'topic_type_hash': type_hash})
        self._topics[channel_id] = _Topic(topic, type_name, profiles, type_hash)
        self._channels[topic] = channel_id
        self.counts[channel_id] = 0
        self.committed[channel_id] = 0
        return channel_id

    def write(self, channel_id: int, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message; hot path, so ``channel_id`` is not checked.

        It is in the file once its chunk closes (here, at ``chunk_size``, or at
        :meth:`close_chunk_if_due`); an ``OSError`` of that write is raised from here.
        """
        self._writer.add_message(
            channel_id=channel_id, log_time=log_time_ns, data=data,
            publish_time=log_time_ns if publish_time_ns is None else publish_time_ns)
        self.counts[channel_id] += 1
        if log_time_ns < self._start_ns:
            self._start_ns = log_time_ns
        if log_time_ns > self._end_ns:
            self._end_ns = log_time_ns
        if self._chunk_opened is None:
            self._chunk_opened = time.monotonic()
        self._chunk_bytes += len(data) + _MESSAGE_OVERHEAD
        if self._chunk_bytes >= self.chunk_size:
            self.close_chunk()

    @property
    def pending(self) -> int:
        """Messages written to the open chunk, not yet in the file."""
        return 0 if self.failed else self.message_count - sum(self.committed.values())

    def close_chunk(self) -> None:
        """Write the open chunk (and fsync it, with ``fsync``); then its messages count."""
        if self.failed is not None:
            raise OSError(f'the bag failed before: {self.failed}')
        if self._chunk_opened is None:
            return
        try:
            self._writer.flush()          # the chunk, its message indexes; the file's buffer
            if self.fsync:
                os.fsync(self._file.fileno())
            self._good_end = self._file.tell()
        except BaseException as exc:
            self.failed = exc
            raise
        self.committed = dict(self.counts)
        self._chunk_bytes = 0
        self._chunk_opened = None

    def close_chunk_if_due(self, now: float | None = None) -> bool:
        """Close the open chunk if its first message is ``chunk_max_s`` old; whether it did."""
        if self._chunk_opened is None or self.chunk_max_s is None:
            return False
        if (time.monotonic() if now is None else now) - self._chunk_opened < self.chunk_max_s:
            return False
        self.close_chunk()
        return True

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    @property
    def bytes_written(self) -> int:
        """Bytes of the .mcap written so far (completed chunks); the last known after a fault."""
        try:
            self._bytes_written = self._file.tell()
        except (OSError, ValueError):   # a closed or failed file
            pass
        return self._bytes_written

    def flush(self) -> None:
        """Push completed chunks to the OS, so a killed process leaves them on disk."""
        self._file.flush()

    def metadata(self) -> dict:
        """The bag's metadata.yaml content (``rosbag2_bagfile_information``)."""
        return _metadata(self.path.name, [(t, self.counts[cid]) for cid, t in self._topics.items()],
                         self._start_ns, self._end_ns)

    def close(self) -> None:
        """Write the last chunk, the summary, the footer and metadata.yaml (idempotent).

        A writer that ``failed`` is aborted instead (:meth:`abort`).
        """
        if self.closed:
            return
        if self.failed is not None:
            self.abort()
            return
        self.closed = True
        info = self.metadata()
        try:
            self._writer.add_metadata('rosbag2', {'serialized_metadata': _dump_yaml(info)})
            self._writer.finish()
            self._file.flush()
            if self.fsync:
                os.fsync(self._file.fileno())
            self._file.close()
        except BaseException as exc:     # a full disk: end the file at its last chunk
            self.failed = exc
            self._cut_back()
            recover_bag(self.folder, in_place=True)
            raise
        self._reserve.unlink(missing_ok=True)
        self.committed = dict(self.counts)
        _write_metadata(self.folder, info, fsync=self.fsync)

    def abort(self) -> int:
        """After a failed write: cut the file back to its last closed chunk and end it
        there (:func:`recover_bag` in place, the reserve file deleted first); the
        messages kept, which are :attr:`committed`. Idempotent."""
        if not self.closed:
            self.closed = True
            if self.failed is None:
                self.failed = OSError('aborted')
            self._cut_back()
        return recover_bag(self.folder, in_place=True)

    def _cut_back(self) -> None:
        try:
            self._file.close()       # its buffer may hold the failed chunk: dropped
        except (OSError, ValueError):
            pass
        os.truncate(self.path, self._good_end)


def _fsync_dir(folder: Path) -> None:
    """Make a new or renamed entry of ``folder`` durable."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_metadata(folder: Path, info: dict, *, fsync: bool) -> None:
    tmp = folder / (METADATA_FILE + '.tmp')
    with open(tmp, 'w') as f:
        f.write(_dump_yaml({'rosbag2_bagfile_information': info}))
        if fsync:
            f.flush()
            os.fsync(f.fileno())
    tmp.replace(folder / METADATA_FILE)
    if fsync:
        _fsync_dir(folder)


def _metadata(file_name: str, topics: list[tuple[_Topic, int]], start_ns: int,
              end_ns: int) -> dict:
    """metadata.yaml's ``rosbag2_bagfile_information`` of one file's topics and counts."""
    count = sum(n for _, n in topics)
    start = start_ns if count else NO_MESSAGES_START_NS
    duration = end_ns - start_ns if count else 0
    return {
        'version': METADATA_VERSION,
        'storage_identifier': STORAGE_ID,
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': count,
        'topics_with_message_count': [
            {'topic_metadata': {
                'name': t.name, 'type': t.type_name,
                'serialization_format': MESSAGE_ENCODING,
                'offered_qos_profiles': t.offered_qos_profiles,
                'type_description_hash': t.type_hash},
             'message_count': n}
            for t, n in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [file_name],
        'files': [{'path': file_name,
                   'starting_time': {'nanoseconds_since_epoch': start},
                   'duration': {'nanoseconds': duration},
                   'message_count': count}],
        'custom_data': None,
        'ros_distro': ROS_DISTRO,
    }


def _dump_yaml(data: dict) -> str:
    return yaml.dump(data, Dumper=_Rosbag2Dumper, default_flow_style=False, sort_keys=False)


def _make_bag_folder(folder: Path) -> None:
    if folder.exists():
        if not folder.is_dir():
            raise ValueError(f'bag folder {folder} exists and is not a folder')
        if any(folder.iterdir()):
            raise ValueError(f'bag folder {folder} already exists and is not empty; '
                             'a bag is never overwritten: choose a new folder or delete it')
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / '.write-test'
        probe.write_bytes(b'')
        probe.unlink()
    except OSError as exc:
        raise ValueError(f'bag folder {folder} is not writable: {exc.strerror}') from None


# -- reading --------------------------------------------------------------------------------

class BagMessage(NamedTuple):
    topic: str
    msg: object          # mcap_ros2 decoded message (attribute access like the ROS class)
    log_time_ns: int


def bag_files(path: str | Path) -> list[Path]:
    """The .mcap files of a bag folder (from metadata.yaml, else every *.mcap), or ``[path]``."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise ValueError(f'bag {path} does not exist')
    meta = path / METADATA_FILE
    if meta.is_file():
        info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
        return [path / Path(p).name for p in info['relative_file_paths']]
    files = sorted(path.glob('*.mcap'))
    if not files:
        raise ValueError(f'bag {path} has neither {METADATA_FILE} nor .mcap files')
    return files


def has_footer(file: str | Path) -> bool:
    """Whether an .mcap ends with a footer and the magic (it was closed cleanly)."""
    with open(file, 'rb') as f:
        f.seek(0, io.SEEK_END)
        if f.tell() < 2 * len(_MAGIC) + _FOOTER_RECORD_SIZE:
            return False
        f.seek(-(len(_MAGIC) + _FOOTER_RECORD_SIZE), io.SEEK_END)
        tail = f.read()
    return tail.endswith(_MAGIC) and tail[0] == 0x02


def read_bag(path: str | Path, *, truncated_ok: bool = False) -> Iterator[BagMessage]:
    """Every message of a bag (folder or .mcap), decoded from the schemas in the file.

    In receive-time order per file. Chunk CRCs are checked. A file without a
    footer (its recorder was killed) raises ValueError unless ``truncated_ok``:
    then its complete records are read in file order.
    """
    decoders = DecoderFactory()
    for file in bag_files(path):
        if has_footer(file):
            with open(file, 'rb') as f:
                reader = make_reader(f, validate_crcs=True, decoder_factories=[decoders])
                for _, channel, message, decoded in reader.iter_decoded_messages(
                        log_time_order=True):
                    yield BagMessage(channel.topic, decoded, message.log_time)
        elif truncated_ok:
            for schema, channel, message in complete_records(file):
                decode = decoders.decoder_for(channel.message_encoding, schema)
                yield BagMessage(channel.topic, decode(message.data), message.log_time)
        else:
            raise ValueError(f'{file} has no MCAP footer (was the recorder killed?); '
                             'read_bag(..., truncated_ok=True) reads its complete chunks, '
                             'recover_bag() rewrites it')


def complete_records(file: Path, ends: list[int] | None = None
                      ) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """(schema, channel, message) of every complete, CRC-valid record, in file order,
    up to the data section's end. ``ends`` gets the offset after each such record."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    size = file.stat().st_size
    with open(file, 'rb') as f:
        head = f.read(len(_MAGIC))
        if head != _MAGIC:
            if _MAGIC.startswith(head):
                return            # killed before its first bytes reached the disk
            raise ValueError(f'{file} is not an MCAP file')
        while True:
            start = f.tell()
            header = f.read(_RECORD_HEADER.size)
            if len(header) < _RECORD_HEADER.size:
                return
            _, length = _RECORD_HEADER.unpack(header)
            if start + _RECORD_HEADER.size + length > size:
                return            # the record the process was writing when it died
            raw = header + f.read(length)
            try:
                record = next(StreamReader(io.BytesIO(raw), skip_magic=True,
                                           emit_chunks=True).records)
                records = (breakup_chunk(record, validate_crc=True)
                           if isinstance(record, Chunk) else [record])
            except (McapError, struct.error, ValueError):
                return
            if isinstance(record, (DataEnd, Footer)):
                return
            if ends is not None:
                ends.append(f.tell())
            for record in records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message) and record.channel_id in channels:
                    channel = channels[record.channel_id]
                    yield schemas.get(channel.schema_id), channel, record
                elif isinstance(record, Footer):
                    return


def recover_bag(folder: str | Path, *, in_place: bool | None = None) -> int:
    """Rewrite a bag whose recorder was killed into a complete one; the messages kept.

    Reads the complete records of the folder's .mcap (everything before the
    chunk the recorder was filling when it died), writes it again with summary
    and footer, and writes metadata.yaml. The original is kept beside it as
    ``<file>.truncated``. Topics without a message in the complete part are
    not kept. A complete bag is left alone.

    ``in_place`` (True, or None when the copy fails for want of space: the disk
    filled): the file is cut after its last complete record and ended there
    with a data end and a footer without summary, which every reader accepts
    (they scan it); no ``.truncated`` copy is kept. The recorder's reserve file
    is deleted first, to make room for the ending and ``metadata.yaml``.
    """
    folder = Path(folder)
    (folder / RESERVE_FILE).unlink(missing_ok=True)
    files = sorted(folder.glob('*.mcap'))
    if len(files) != 1:
        raise ValueError(f'folder {folder} must hold exactly one .mcap file, found {len(files)}')
    damaged = files[0]
    if has_footer(damaged) and (folder / METADATA_FILE).is_file():
        info = yaml.safe_load((folder / METADATA_FILE).read_text())
        return info['rosbag2_bagfile_information']['message_count']
    if in_place:
        return _recover_in_place(damaged)
    try:
        return _recover_by_copy(folder, damaged)
    except OSError:
        if in_place is None:
            return _recover_in_place(damaged)
        raise


def _recover_by_copy(folder: Path, damaged: Path) -> int:
    staging = folder / '.recovering'
    try:
        with BagWriter(staging, file_name=damaged.name) as writer:
            ids: dict[int, int] = {}
            for schema, channel, message in complete_records(damaged):
                if channel.id not in ids:
                    ids[channel.id] = writer.add_topic(
                        channel.topic, schema.name if schema else '',
                        offered_qos_profiles=_channel_qos(channel),
                        type_hash=channel.metadata.get('topic_type_hash', ''),
                        definition=schema.data.decode() if schema else '')
                writer.write(ids[channel.id], message.data, message.log_time,
                             message.publish_time)
        damaged.replace(damaged.with_name(damaged.name + TRUNCATED_SUFFIX))
        (staging / damaged.name).replace(damaged)
        (staging / METADATA_FILE).replace(folder / METADATA_FILE)
    except ValueError as exc:          # BagWriter's, for an OSError: the disk
        raise OSError(str(exc)) from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return writer.message_count


def _channel_qos(channel: Channel) -> list:
    return yaml.safe_load(channel.metadata.get('offered_qos_profiles', '[]')) or []


def _recover_in_place(file: Path) -> int:
    """Cut ``file`` after its last complete record, end it there; metadata.yaml. The count."""
    ends: list[int] = []
    topics: dict[int, _Topic] = {}
    counts: dict[int, int] = {}
    start, end = NO_MESSAGES_START_NS, 0
    for schema, channel, message in complete_records(file, ends):
        if channel.id not in topics:
            topics[channel.id] = _Topic(channel.topic, schema.name if schema else '',
                                        _channel_qos(channel),
                                        channel.metadata.get('topic_type_hash', ''))
            counts[channel.id] = 0
        counts[channel.id] += 1
        start, end = min(start, message.log_time), max(end, message.log_time)
    if not ends:
        raise ValueError(f'{file} holds no complete MCAP record to keep')
    # DataEnd (crc 0: not computed), Footer (no summary), the closing magic.
    tail = (struct.pack('<BQI', 0x0F, 4, 0) + struct.pack('<BQQQI', 0x02, 20, 0, 0, 0)
            + _MAGIC)
    with open(file, 'r+b') as f:
        f.truncate(ends[-1])
        f.seek(ends[-1])
        f.write(tail)
        f.flush()
        os.fsync(f.fileno())
    _write_metadata(file.parent, _metadata(
        file.name, [(topics[cid], counts[cid]) for cid in topics], start, end), fsync=True)
    return sum(counts.values())
