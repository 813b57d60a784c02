"""Validates MCAP files written by momad with the independent Python `mcap` reader.

Usage: mcap_validate.py <schemas dir> <file.mcap>... [--expect-topic T]...

For every file: the header/summary/CRCs validate (`validate_crcs=True`); every message of a
`jsonschema`-encoded channel parses as JSON and — when its schema is a Foxglove type — validates
against the official Foxglove JSON schema (from @foxglove/schemas, with additionalProperties: false
added recursively, so unknown fields are errors too); CompressedImage payloads decode to JPEG bytes;
log times are monotonic in log-time order; the statistics' message count equals the messages read.
Prints a JSON summary per file and exits non-zero on the first failure.
"""
import base64
import json
import os
import sys

import jsonschema
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader


def strict(schema):
    if isinstance(schema, dict):
        out = {k: strict(v) for k, v in schema.items()}
        if out.get("type") == "object" and "properties" in out:
            out.setdefault("additionalProperties", False)
        return out
    if isinstance(schema, list):
        return [strict(v) for v in schema]
    return schema


def main():
    args = sys.argv[1:]
    expect = []
    files = []
    schemas_dir = args[0]
    i = 1
    while i < len(args):
        if args[i] == "--expect-topic":
            expect.append(args[i + 1])
            i += 2
        else:
            files.append(args[i])
            i += 1
    validators = {}
    for name in os.listdir(schemas_dir):
        if name.endswith(".json"):
            with open(os.path.join(schemas_dir, name)) as f:
                s = json.load(f)
            validators[s["title"]] = jsonschema.Draft7Validator(strict(s))
    if not validators:
        sys.exit(f"no Foxglove schemas in {schemas_dir}")
    for path in files:
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
            topics = {}
            last = -1
            n = 0
            validated = 0
            for schema, channel, message in reader.iter_messages(log_time_order=True):
                n += 1
                if message.log_time < last:
                    sys.exit(f"{path}: log times go backwards on {channel.topic}")
                last = message.log_time
                topics[channel.topic] = topics.get(channel.topic, 0) + 1
                if channel.message_encoding != "json":
                    sys.exit(f"{path}: {channel.topic} has encoding {channel.message_encoding}, expected json")
                msg = json.loads(message.data)
                if schema is not None and schema.name.startswith("foxglove."):
                    v = validators.get(schema.name)
                    if v is None:
                        sys.exit(f"{path}: unknown Foxglove schema {schema.name}")
                    errors = sorted(v.iter_errors(msg), key=lambda e: e.path)
                    if errors:
                        sys.exit(f"{path}: {channel.topic} message {n} does not validate as {schema.name}: {errors[0].message} at {list(errors[0].path)}")
                    validated += 1
                    if schema.name == "foxglove.CompressedImage":
                        if base64.b64decode(msg["data"])[:2] != b"\xff\xd8":
                            sys.exit(f"{path}: {channel.topic} message {n} is not a JPEG")
            if summary is None or summary.statistics is None:
                sys.exit(f"{path}: no summary/statistics section")
            if summary.statistics.message_count != n:
                sys.exit(f"{path}: statistics say {summary.statistics.message_count} messages, read {n}")
            compressions = sorted({c.compression for c in summary.chunk_indexes})
            meta = [m.name for m in reader.iter_metadata()]
        with open(path, "rb") as f:
            records = sum(1 for _ in StreamReader(f, validate_crcs=True).records)
        for t in expect:
            if t not in topics:
                sys.exit(f"{path}: expected topic {t}, found {sorted(topics)}")
        print(json.dumps({"file": os.path.basename(path), "messages": n, "validated": validated, "topics": topics,
                          "compression": compressions, "metadata": meta, "records": records}))


if __name__ == "__main__":
    main()
