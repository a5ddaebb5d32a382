// The Foxglove WebSocket protocol's reference client (@foxglove/ws-protocol over the `ws`
// package) against `dualarm foxglove`, for tests/foxglove.rs. It subscribes to every channel
// advertised, keeps what arrives until the server closes the connection, then checks:
//   - every channel in EXPECTED_FILE (the stack channels of the recorded run, one per line,
//     written by the test before it stops the bridge) is advertised as JSON with a JSON schema;
//   - every message of those channels parses as JSON whose keys are the members of its type
//     in lcmtypes/<type>.lcm (read here from the .lcm source, not from the bridge's schema);
//   - /tf and /scene messages arrive (protobuf, decoded with their advertised descriptors);
//   - each arm's tool frame (world -> base -> joint1..N -> tool composed) equals the EE_STATE
//     position of the same arm status seq (the scene's arm_seq) to 1e-6 m.
// Prints "ok: ..." and exits 0, or prints every failure and exits 1.
// Usage: node check.mjs ws://127.0.0.1:PORT EXPECTED_FILE LCMTYPES_DIR
import fs from "node:fs";
import path from "node:path";
import wsProtocol from "@foxglove/ws-protocol";
import { WebSocket } from "ws";
const { FoxgloveClient } = wsProtocol;
import protobuf from "protobufjs";
import descriptor from "protobufjs/ext/descriptor/index.js";

const [url, expectedFile, lcmDir] = process.argv.slice(2);
const failures = [];
const fail = (m) => failures.push(m);

const channels = new Map(); // subscription id -> channel
const messages = new Map(); // topic -> [{ time, value }]
const decoders = new Map(); // channel id -> bytes => value

function decoderFor(ch) {
  if (ch.encoding === "json") {
    const text = new TextDecoder();
    return (bytes) => JSON.parse(text.decode(bytes));
  }
  if (ch.encoding === "protobuf") {
    const set = descriptor.FileDescriptorSet.decode(Buffer.from(ch.schema, "base64"));
    const type = protobuf.Root.fromDescriptor(set).lookupType(ch.schemaName);
    return (bytes) => type.toObject(type.decode(bytes), { longs: Number, enums: String, defaults: true });
  }
  return null;
}

let connected = false;
// The Rust SDK's server names the protocol `foxglove.sdk.v1` (the same messages as
// `foxglove.websocket.v1`, which the client names); the client takes any compatible name.
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
client.on("open", () => {
  connected = true;
  console.error("client: connected");
});
client.on("error", (e) => console.error(`client: error: ${e}`));
// Subscribing 100 ms after an advertisement: the SDK's server sends the advertisement before it
// records the channel as advertised to this client, and drops a subscription that comes back
// faster than that (loopback). What is sent meanwhile is not lost: on a subscription the
// bridge sends the channel's newest message.
client.on("advertise", (list) => setTimeout(() => subscribe(list), 100));
function subscribe(list) {
  for (const ch of list) {
    const id = client.subscribe(ch.id);
    channels.set(id, ch);
    try {
      decoders.set(id, decoderFor(ch));
    } catch (e) {
      fail(`${ch.topic}: no decoder for ${ch.encoding}/${ch.schemaName}: ${e}`);
    }
  }
}
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const ch = channels.get(subscriptionId);
  const decode = decoders.get(subscriptionId);
  if (!ch || !decode) return;
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  let value;
  try {
    value = decode(bytes);
  } catch (e) {
    fail(`${ch.topic}: a message does not decode as ${ch.encoding}: ${e}`);
    return;
  }
  if (!messages.has(ch.topic)) messages.set(ch.topic, []);
  messages.get(ch.topic).push({ time: timestamp, value });
});
client.on("close", () => {
  if (!connected) fail(`never connected to ${url}`);
  check();
});

// Member names of an .lcm struct, in order (comments stripped; constants are not members).
function lcmMembers(schemaName) {
  const file = path.join(lcmDir, `${schemaName.split(".").pop()}.lcm`);
  const text = fs.readFileSync(file, "utf8").replace(/\/\/.*$/gm, "");
  const body = text.slice(text.indexOf("{") + 1, text.lastIndexOf("}"));
  return body
    .split(";")
    .map((s) => s.trim())
    .filter((s) => s && !s.startsWith("const "))
    .map((s) => s.split(/\s+/)[1].replace(/\[.*$/, ""));
}

// Quaternion (x, y, z, w) rotation of v.
function rotate(q, v) {
  const { x, y, z, w } = q;
  const t = [2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0])];
  return [
    v[0] + w * t[0] + (y * t[2] - z * t[1]),
    v[1] + w * t[1] + (z * t[0] - x * t[2]),
    v[2] + w * t[2] + (x * t[1] - y * t[0]),
  ];
}
function multiply(a, b) {
  return {
    w: a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z,
    x: a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
    y: a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
    z: a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
  };
}
const stampKey = (t) => `${t.seconds ?? t.sec}.${t.nanos ?? t.nsec}`;

function check() {
  const expected = fs.readFileSync(expectedFile, "utf8").split("\n").filter(Boolean);
  const byTopic = new Map([...channels.values()].map((c) => [c.topic, c]));
  for (const topic of expected) {
    const ch = byTopic.get(topic);
    if (!ch) {
      fail(`${topic}: not advertised`);
      continue;
    }
    if (ch.encoding !== "json" || ch.schemaEncoding !== "jsonschema") {
      fail(`${topic}: advertised as ${ch.encoding}/${ch.schemaEncoding}, not json/jsonschema`);
      continue;
    }
    const schema = JSON.parse(ch.schema);
    const members = lcmMembers(ch.schemaName);
    // JSON objects are unordered: the names are compared as sets.
    const same = (keys) => JSON.stringify([...keys].sort()) === JSON.stringify([...members].sort());
    if (!same(Object.keys(schema.properties))) {
      fail(`${topic}: schema properties ${Object.keys(schema.properties)} are not ${members}`);
    }
    const got = messages.get(topic) ?? [];
    if (got.length === 0) fail(`${topic}: no message arrived`);
    for (const m of got) {
      if (!same(Object.keys(m.value))) {
        fail(`${topic}: message keys ${Object.keys(m.value)} are not ${members}`);
        break;
      }
    }
  }
  for (const topic of ["/tf", "/scene", "/formation"]) {
    if (!(messages.get(topic) ?? []).length) fail(`${topic}: no message arrived`);
  }
  // arm -> time stamp -> arm_seq, from the scene's skeleton entities.
  const seqAt = new Map();
  for (const { value } of messages.get("/scene") ?? []) {
    for (const e of value.entities) {
      if (!e.id.endsWith("/skeleton")) continue;
      const arm = e.id.slice(0, -"/skeleton".length);
      const seq = e.metadata.find((kv) => kv.key === "arm_seq");
      if (!seq) fail(`/scene: ${e.id} without arm_seq`);
      else {
        if (!seqAt.has(arm)) seqAt.set(arm, new Map());
        seqAt.get(arm).set(stampKey(e.timestamp), Number(seq.value));
      }
    }
  }
  // arm -> arm_seq -> tool position, from EE_STATE.
  const eeAt = new Map();
  for (const { value } of messages.get("EE_STATE") ?? []) {
    for (const a of value.arms) {
      if (!eeAt.has(a.arm_name)) eeAt.set(a.arm_name, new Map());
      eeAt.get(a.arm_name).set(a.arm_seq, a.position);
    }
  }
  const compared = new Map();
  let worst = 0;
  for (const { value } of messages.get("/tf") ?? []) {
    const byChild = new Map(value.transforms.map((t) => [t.childFrameId ?? t.child_frame_id, t]));
    for (const arm of seqAt.keys()) {
      const tool = byChild.get(`${arm}/tool`);
      if (!tool) {
        fail(`/tf: no ${arm}/tool frame`);
        continue;
      }
      // Compose from the tool up to the world frame.
      let p = [0, 0, 0];
      let frame = tool;
      let hops = 0;
      while (frame) {
        const t = frame.translation;
        p = rotate(frame.rotation, p).map((c, i) => c + [t.x, t.y, t.z][i]);
        const parent = frame.parentFrameId ?? frame.parent_frame_id;
        if (parent === "world") break;
        frame = byChild.get(parent);
        if (!frame || ++hops > 64) {
          fail(`/tf: ${arm}/tool does not reach world (stuck at ${parent})`);
          frame = null;
          p = null;
        }
      }
      if (!p) continue;
      const seq = seqAt.get(arm).get(stampKey(tool.timestamp));
      const ee = seq === undefined ? undefined : eeAt.get(arm)?.get(seq);
      if (ee === undefined) continue;
      const d = Math.hypot(p[0] - ee[0], p[1] - ee[1], p[2] - ee[2]);
      worst = Math.max(worst, d);
      if (d > 1e-6) fail(`${arm} seq ${seq}: tool frame at ${p}, EE_STATE at ${ee} (${d} m apart)`);
      compared.set(arm, (compared.get(arm) ?? 0) + 1);
    }
  }
  const arms = [...seqAt.keys()];
  if (arms.length === 0) fail("/scene: no arm skeleton entity");
  for (const arm of arms) {
    if ((compared.get(arm) ?? 0) < 3) {
      fail(`${arm}: only ${compared.get(arm) ?? 0} tool frames matched an EE_STATE of the same arm_seq`);
    }
  }
  if (failures.length) {
    for (const f of failures.slice(0, 40)) console.log(`FAIL ${f}`);
    process.exit(1);
  }
  const counts = [...messages].map(([t, m]) => `${t}=${m.length}`).join(" ");
  console.log(`ok: ${expected.length} stack channels, arms ${arms.join(",")} matched ${[...compared.values()].join(",")} frames (worst ${worst.toExponential(2)} m); ${counts}`);
  process.exit(0);
}
