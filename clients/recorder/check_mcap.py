#!/usr/bin/env python3
"""Independent check of an apprentice-recorder MCAP file with the `mcap`
PyPI package (not the Rust reader the recorder writes with).

Checks that every channel has a schema, that every JSON message parses and
satisfies its channel's JSON schema (the subset the recorder's schemas use:
type, properties, required, items, minimum, maximum, minItems, maxItems,
oneOf of consts), and that every exact (`apprentice-repr-c`) message is as
long as its layout says (the camera: header plus height * stride bytes).
Prints the message count per topic; with --json one JSON object.

    python3 -m venv .venv && .venv/bin/pip install mcap
    .venv/bin/python clients/recorder/check_mcap.py run.mcap [--truncated] [--json]

--truncated reads a file without its summary (a killed recorder's) with the
streaming reader and stops at the first damaged record. Exit code 0 when
every check passed and at least one message was read, 1 otherwise.
"""

import argparse
import json
import struct
import sys
from collections import Counter

from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Channel, Message, Schema


def check(schema, value, path="/"):
    """Returns None or a string naming the first violation."""
    if not isinstance(schema, dict):
        return None
    ty = schema.get("type")
    types = {
        "object": lambda v: isinstance(v, dict),
        "array": lambda v: isinstance(v, list),
        "string": lambda v: isinstance(v, str),
        "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
        "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
        "boolean": lambda v: isinstance(v, bool),
    }
    if ty in types and not types[ty](value):
        return f"{path}: expected {ty}, got {value!r:.60}"
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if "minimum" in schema and value < schema["minimum"]:
            return f"{path}: {value} below minimum {schema['minimum']}"
        if "maximum" in schema and value > schema["maximum"]:
            return f"{path}: {value} above maximum {schema['maximum']}"
    options = schema.get("oneOf")
    if options and all("const" in o for o in options):
        if value not in [o["const"] for o in options]:
            return f"{path}: {value!r} is none of the allowed values"
    if isinstance(value, dict):
        for k in schema.get("required", []):
            if k not in value:
                return f"{path}: required property {k!r} missing"
        for k, sub in schema.get("properties", {}).items():
            if k in value:
                e = check(sub, value[k], f"{path.rstrip('/')}/{k}")
                if e:
                    return e
    if isinstance(value, list):
        if "minItems" in schema and len(value) < schema["minItems"]:
            return f"{path}: {len(value)} items, at least {schema['minItems']}"
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            return f"{path}: {len(value)} items, at most {schema['maxItems']}"
        if "items" in schema:
            for i, v in enumerate(value):
                e = check(schema["items"], v, f"{path.rstrip('/')}/{i}")
                if e:
                    return e
    return None


class Checker:
    def __init__(self):
        self.counts = Counter()
        self.errors = []
        self.parsed = {}

    def error(self, msg):
        if len(self.errors) < 20:
            self.errors.append(msg)
        elif len(self.errors) == 20:
            self.errors.append("... more errors not shown")

    def message(self, schema, channel, message):
        topic = channel.topic
        self.counts[topic] += 1
        if schema is None or channel.schema_id == 0:
            self.error(f"{topic}: channel has no schema")
            return
        key = schema.id
        if key not in self.parsed:
            try:
                self.parsed[key] = json.loads(schema.data)
            except ValueError as e:
                self.error(f"{topic}: schema {schema.name} is not JSON: {e}")
                self.parsed[key] = None
        doc = self.parsed[key]
        if doc is None:
            return
        data = message.data
        if channel.message_encoding == "json":
            if schema.encoding != "jsonschema":
                self.error(f"{topic}: json channel with schema encoding {schema.encoding}")
            try:
                value = json.loads(data)
            except ValueError as e:
                self.error(f"{topic}: message {message.sequence} is not JSON: {e}")
                return
            e = check(doc, value)
            if e:
                self.error(f"{topic}: message {message.sequence} breaks {schema.name}: {e}")
        elif channel.message_encoding == "apprentice-repr-c":
            size = doc.get("size_bytes")
            if doc.get("trailing"):
                if len(data) < size:
                    self.error(f"{topic}: {len(data)} bytes, header alone is {size}")
            elif len(data) != size:
                self.error(f"{topic}: {len(data)} bytes, layout says {size}")
            if len(data) >= 8:
                (stamp,) = struct.unpack_from("<Q", data, 0)
                if stamp != message.publish_time:
                    self.error(f"{topic}: publish_time {message.publish_time} != stamp_ns {stamp}")
        else:
            self.error(f"{topic}: unknown message encoding {channel.message_encoding}")


def read_complete(path, checker):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            checker.error("no summary section (use --truncated for a killed recording)")
        else:
            for ch in summary.channels.values():
                if ch.schema_id == 0 or ch.schema_id not in summary.schemas:
                    checker.error(f"{ch.topic}: channel has no schema")
        for schema, channel, message in reader.iter_messages():
            checker.message(schema, channel, message)


def read_truncated(path, checker):
    schemas, channels = {}, {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False, emit_chunks=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    ch = channels.get(record.channel_id)
                    if ch is None:
                        checker.error(f"message on unknown channel {record.channel_id}")
                        continue
                    checker.message(schemas.get(ch.schema_id), ch, record)
        except Exception as e:  # the damaged tail of a killed recording
            print(f"check_mcap: stream ended: {type(e).__name__}: {e}", file=sys.stderr)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("file")
    ap.add_argument("--truncated", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    checker = Checker()
    try:
        (read_truncated if args.truncated else read_complete)(args.file, checker)
    except Exception as e:  # unreadable file: report, do not trace back
        checker.error(f"{args.file}: {type(e).__name__}: {e} (a killed recording: --truncated)")
    total = sum(checker.counts.values())
    if total == 0:
        checker.error("no message read: nothing was checked")
    ok = not checker.errors
    if args.json:
        print(json.dumps({"ok": ok, "messages": total, "topics": checker.counts, "errors": checker.errors}))
    else:
        for topic, n in sorted(checker.counts.items()):
            print(f"{n:9d}  {topic}")
        for e in checker.errors:
            print(f"error: {e}", file=sys.stderr)
        print(f"check_mcap: {total} messages, {'ok' if ok else f'{len(checker.errors)} error(s)'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
