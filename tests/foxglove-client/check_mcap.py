"""`dualarm export LOG --mcap FILE` read back with the MCAP reference reader (PyPI `mcap`), for
tests/foxglove.rs. Checks: one channel per stack channel of the log plus the scene's (/tf,
/scene, /formation); per stack channel as many messages as the log holds of the run's stack
(counted here from the LCM log itself); every channel with a schema (JSON schemas that parse,
whose properties are the message's keys); log times non-decreasing in file order.
Prints "ok: ..." and exits 0, or every failure and exits 1.
Usage: python3 check_mcap.py FILE.mcap FILE.lcmlog
"""

import json
import struct
import sys
from collections import Counter

from mcap.reader import make_reader

SCENE = {"/tf", "/scene", "/formation"}
SYNC = 0xEDA1DA01


def lcm_log_counts(path):
    """Messages per channel of the run's stack (the stack of the first LAUNCH_CONFIG)."""
    events = []
    with open(path, "rb") as f:
        data = f.read()
    at = 0
    while at + 28 <= len(data):
        sync, _num, _time, chan_len, data_len = struct.unpack_from(">IqqII", data, at)
        if sync != SYNC:
            raise SystemExit(f"FAIL {path}: no sync word at byte {at}")
        at += 28
        channel = data[at : at + chan_len].decode()
        at += chan_len
        payload = data[at : at + data_len]
        at += data_len
        # Every stack message: fingerprint, utime, stack_id (big-endian int64s).
        stack = struct.unpack_from(">q", payload, 16)[0] if len(payload) >= 24 else None
        events.append((channel, stack))
    stack = next(s for c, s in events if c == "LAUNCH_CONFIG")
    return Counter(c for c, s in events if s == stack)


def main():
    mcap_path, log_path = sys.argv[1], sys.argv[2]
    failures = []
    expected = lcm_log_counts(log_path)
    counts = Counter()
    last_time = -1
    keys_checked = set()
    with open(mcap_path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            counts[topic] += 1
            if message.log_time < last_time:
                failures.append(f"{topic}: log time {message.log_time} after {last_time}")
            last_time = max(last_time, message.log_time)
            if schema is None or not schema.data:
                failures.append(f"{topic}: no schema")
                continue
            if schema.encoding == "jsonschema" and topic not in keys_checked:
                keys_checked.add(topic)
                properties = sorted(json.loads(schema.data)["properties"])
                keys = sorted(json.loads(message.data))
                if channel.message_encoding != "json" or keys != properties:
                    failures.append(f"{topic}: message keys {keys} are not the schema's {properties}")
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
    stack_topics = topics - SCENE
    if stack_topics != set(expected):
        failures.append(f"stack channels {sorted(stack_topics)} are not the log's {sorted(expected)}")
    if len(topics) != len(summary.channels):
        failures.append("a topic has more than one channel")
    for topic, n in sorted(expected.items()):
        if counts[topic] != n:
            failures.append(f"{topic}: {counts[topic]} messages, the log has {n}")
    for topic in sorted(SCENE):
        if counts[topic] == 0:
            failures.append(f"{topic}: no message")
    if failures:
        for line in failures[:40]:
            print(f"FAIL {line}")
        sys.exit(1)
    print(
        f"ok: {len(expected)} stack channels, {sum(expected.values())} messages as in the log, "
        f"scene {counts['/tf']} /tf, {counts['/scene']} /scene, {counts['/formation']} /formation"
    )


if __name__ == "__main__":
    main()
