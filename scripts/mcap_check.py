#!/usr/bin/env python3
"""Checks an `observe record` MCAP file with readers that share no code with refsense.

Reads the file with the `mcap` library and decodes every message of every Foxglove view
channel (a channel whose metadata has `refsense_view_of`, or whose topic starts /foxglove/):

* protobuf channels must name a schema Foxglove knows (foxglove.RawImage,
  foxglove.ImageAnnotations, foxglove.Log); the schema in the file must be a FileDescriptorSet
  holding that message, and every message is decoded with Foxglove's own precompiled classes
  (foxglove-schemas-protobuf), then checked for what Foxglove needs to draw it (image size,
  encoding, step);
* json channels must carry a `jsonschema` schema; every message must be JSON that the schema
  accepts (jsonschema's validator).

The raw refsense channels (`refsense-raw-v1`, what `observe replay` reads) are counted only.
Prints the channel table (topic, encoding, schema, messages). `--expect TOPIC` (repeatable):
that view channel must exist and hold at least one message. Exit status 1 on any failure,
with one line per failure on stderr.

Usage: mcap_check.py FILE.mcap [--expect /foxglove/camera ...] [--json]
"""

import argparse
import json
import sys

from mcap.reader import make_reader
from google.protobuf import descriptor_pb2

from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
import jsonschema

KNOWN_PROTOBUF = {
    "foxglove.RawImage": RawImage,
    "foxglove.ImageAnnotations": ImageAnnotations,
    "foxglove.Log": Log,
}
# Bytes per pixel of the RawImage encodings refsense writes.
IMAGE_BPP = {"yuyv": 2, "rgb8": 3, "mono8": 1}
RAW_ENCODING = "refsense-raw-v1"


def check_image(img):
    bpp = IMAGE_BPP.get(img.encoding)
    if bpp is None:
        return f"encoding {img.encoding!r} is not one of {sorted(IMAGE_BPP)}"
    if img.width == 0 or img.height == 0:
        return f"size {img.width}x{img.height}"
    if img.step < img.width * bpp:
        return f"step {img.step} < width {img.width} x {bpp}"
    if len(img.data) < img.step * img.height:
        return f"data {len(img.data)} bytes < step {img.step} x height {img.height}"
    if not img.HasField("timestamp"):
        return "no timestamp"
    return None


def check_annotations(ann):
    for p in ann.points:
        for pt in p.points:
            if pt.x != pt.x or pt.y != pt.y:
                return "NaN point"
    if not ann.HasField("timestamp"):
        return "no timestamp"
    return None


def check_log(line):
    if not line.message:
        return "empty message"
    if not line.HasField("timestamp"):
        return "no timestamp"
    return None


CHECKS = {
    "foxglove.RawImage": check_image,
    "foxglove.ImageAnnotations": check_annotations,
    "foxglove.Log": check_log,
}


def descriptor_has(data, full_name):
    fds = descriptor_pb2.FileDescriptorSet()
    fds.ParseFromString(data)
    for f in fds.file:
        for m in f.message_type:
            name = f"{f.package}.{m.name}" if f.package else m.name
            if name == full_name:
                return True
    return False


class Channel:
    def __init__(self, channel, schema):
        self.topic = channel.topic
        self.encoding = channel.message_encoding
        self.schema_name = schema.name if schema else None
        self.schema_encoding = schema.encoding if schema else None
        self.view = "refsense_view_of" in channel.metadata or channel.topic.startswith("/foxglove/")
        self.messages = 0
        self.decoded = 0
        self.problem = None  # a problem of the channel itself (unknown schema, ...)
        self.bad = []  # (sequence, reason) of messages that failed
        self.cls = None
        self.validator = None
        if not self.view:
            if self.encoding != RAW_ENCODING:
                self.problem = f"neither a view nor a raw refsense channel ({self.encoding})"
            return
        if schema is None:
            self.problem = "no schema"
        elif self.encoding == "protobuf":
            if schema.encoding != "protobuf":
                self.problem = f"schema encoding {schema.encoding!r}, expected 'protobuf'"
            elif schema.name not in KNOWN_PROTOBUF:
                self.problem = f"protobuf schema {schema.name!r} is not one of {sorted(KNOWN_PROTOBUF)}"
            elif not descriptor_has(schema.data, schema.name):
                self.problem = f"the schema's FileDescriptorSet holds no message {schema.name}"
            else:
                self.cls = KNOWN_PROTOBUF[schema.name]
        elif self.encoding == "json":
            if schema.encoding != "jsonschema":
                self.problem = f"schema encoding {schema.encoding!r}, expected 'jsonschema'"
            else:
                try:
                    js = json.loads(schema.data)
                    jsonschema.Draft202012Validator.check_schema(js)
                    self.validator = jsonschema.Draft202012Validator(js)
                except Exception as e:  # noqa: BLE001 - any reason makes the schema unusable
                    self.problem = f"bad JSON schema: {e}"
        else:
            self.problem = f"message encoding {self.encoding!r}, expected protobuf or json"

    def add(self, message):
        self.messages += 1
        if not self.view or self.problem:
            return
        try:
            if self.cls is not None:
                msg = self.cls()
                msg.ParseFromString(message.data)
                why = CHECKS[self.schema_name](msg)
            else:
                value = json.loads(message.data)
                errors = list(self.validator.iter_errors(value))
                why = errors[0].message if errors else None
        except Exception as e:  # noqa: BLE001 - a message that does not decode is a failure
            why = f"does not decode: {e}"
        if why is None:
            self.decoded += 1
        elif len(self.bad) < 5:
            self.bad.append((message.sequence, why))
        else:
            self.bad.append(None)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file")
    ap.add_argument("--expect", action="append", default=[], help="view topic that must have messages")
    ap.add_argument("--json", action="store_true", help="print the table as one JSON object")
    args = ap.parse_args()

    channels = {}
    try:
        with open(args.file, "rb") as f:
            reader = make_reader(f)
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                c = channels.get(channel.id)
                if c is None:
                    c = channels[channel.id] = Channel(channel, schema)
                c.add(message)
    except OSError as e:
        print(f"mcap_check: cannot read {args.file}: {e}", file=sys.stderr)
        return 1
    except Exception as e:  # noqa: BLE001 - the mcap library's own errors
        print(f"mcap_check: {args.file}: not a readable MCAP file: {e}", file=sys.stderr)
        return 1

    failures = []
    for c in channels.values():
        if c.problem:
            failures.append(f"{c.topic}: {c.problem}")
        for b in c.bad:
            if b is None:
                continue
            failures.append(f"{c.topic}: message sequence {b[0]}: {b[1]}")
        if c.view and not c.problem and c.decoded != c.messages:
            failures.append(f"{c.topic}: {c.messages - c.decoded} of {c.messages} messages failed")
    by_topic = {c.topic: c for c in channels.values()}
    for t in args.expect:
        c = by_topic.get(t)
        if c is None:
            failures.append(f"{t}: expected view channel missing")
        elif c.messages == 0:
            failures.append(f"{t}: expected view channel has no message")

    rows = sorted(channels.values(), key=lambda c: (not c.view, c.topic))
    if args.json:
        print(json.dumps({
            "file": args.file,
            "channels": [
                {"topic": c.topic, "message_encoding": c.encoding, "schema": c.schema_name,
                 "schema_encoding": c.schema_encoding, "view": c.view, "messages": c.messages,
                 "decoded": c.decoded if c.view else None}
                for c in rows
            ],
            "failures": failures,
        }))
    else:
        header = ("topic", "message encoding", "schema (encoding)", "messages", "decoded")
        table = [header]
        for c in rows:
            schema = f"{c.schema_name} ({c.schema_encoding})" if c.schema_name else "-"
            decoded = str(c.decoded) if c.view else "raw (replay)"
            table.append((c.topic, c.encoding, schema, str(c.messages), decoded))
        widths = [max(len(r[i]) for r in table) for i in range(len(header))]
        for r in table:
            print("  ".join(v.ljust(w) for v, w in zip(r, widths)).rstrip())
    for f in failures:
        print(f"mcap_check: FAIL: {f}", file=sys.stderr)
    if failures:
        return 1
    print(f"mcap_check: OK: {sum(c.view for c in channels.values())} view channels, every message decoded",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
