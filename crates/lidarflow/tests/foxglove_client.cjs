// A Foxglove WebSocket client for tests/viewer.rs: Foxglove's own protocol client
// (npm @foxglove/ws-protocol, FoxgloveClient) over the `ws` package, decoding messages
// with protobufjs from the schemas the server advertised (not from lidarflow's code).
//
//   node foxglove_client.cjs ws://127.0.0.1:PORT TOPIC...
//
// Subscribes to every advertised channel, waits until each TOPIC has delivered a
// message, and prints one JSON object: the server's name, the advertised channels, and
// per topic what its first message decoded to. Exits 1 (after printing what it has)
// when that takes longer than 30 s.
"use strict";
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");
const protobuf = require("protobufjs");
const descriptor = require("protobufjs/ext/descriptor");

const [url, ...wanted] = process.argv.slice(2);
const result = { serverInfo: null, subprotocol: null, channels: [], messages: {} };
const channels = new Map(); // channel id -> { topic, schemaName, type }
const subscriptions = new Map(); // subscription id -> channel id

function finish(code) {
  process.stdout.write(JSON.stringify(result) + "\n");
  process.exit(code);
}
setTimeout(() => finish(1), 30000);

const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
ws.on("upgrade", (res) => {
  result.subprotocol = res.headers["sec-websocket-protocol"] || null;
});
const client = new FoxgloveClient({ ws });
client.on("error", (e) => {
  result.error = String(e && e.message ? e.message : e);
});
client.on("serverInfo", (info) => {
  result.serverInfo = info.name;
});
client.on("advertise", (advertised) => {
  for (const c of advertised) {
    result.channels.push({
      id: c.id,
      topic: c.topic,
      encoding: c.encoding,
      schemaName: c.schemaName,
      schemaEncoding: c.schemaEncoding,
    });
    const set = descriptor.FileDescriptorSet.decode(Buffer.from(c.schema, "base64"));
    const root = protobuf.Root.fromDescriptor(set);
    channels.set(c.id, { topic: c.topic, schemaName: c.schemaName, type: root.lookupType(c.schemaName) });
    subscriptions.set(client.subscribe(c.id), c.id);
  }
});

// google.protobuf.Timestamp, as toObject gives it: seconds (a Number) and nanos.
function seconds(t) {
  return t ? Number(t.seconds || 0) + Number(t.nanos || 0) * 1e-9 : null;
}

function decodeCloud(cloud) {
  const data = cloud.data;
  const view = new DataView(data.buffer, data.byteOffset, data.byteLength);
  const stride = cloud.point_stride;
  const fields = {};
  for (const f of cloud.fields) fields[f.name] = f.offset;
  const count = stride > 0 ? Math.floor(data.byteLength / stride) : 0;
  const points = [];
  let sumX = 0;
  for (let i = 0; i < count; i++) {
    const at = i * stride;
    const x = view.getFloat32(at + fields.x, true);
    sumX += x;
    if (i < 10) {
      points.push({
        x,
        y: view.getFloat32(at + fields.y, true),
        z: view.getFloat32(at + fields.z, true),
        cluster: view.getUint16(at + fields.cluster, true),
        label: view.getUint8(at + fields.label),
      });
    }
  }
  return {
    frameId: cloud.frame_id,
    stamp: seconds(cloud.timestamp),
    stride,
    fields: cloud.fields.map((f) => f.name),
    count,
    sumX,
    points,
  };
}

function decodeScene(update) {
  const entity = update.entities[0] || { cubes: [] };
  return {
    entities: update.entities.length,
    frameId: entity.frame_id,
    stamp: seconds(entity.timestamp),
    cubes: entity.cubes.map((c) => ({
      x: c.pose.position.x,
      y: c.pose.position.y,
      z: c.pose.position.z,
      length: c.size.x,
    })),
  };
}

client.on("message", ({ subscriptionId, timestamp, data }) => {
  const channel = channels.get(subscriptions.get(subscriptionId));
  if (!channel || result.messages[channel.topic]) return;
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  // Field names as the schema spells them (frame_id), 64-bit integers as Numbers.
  const message = channel.type.toObject(channel.type.decode(bytes), {
    longs: Number,
    defaults: true,
  });
  let decoded;
  if (channel.schemaName === "foxglove.PointCloud") decoded = decodeCloud(message);
  else if (channel.schemaName === "foxglove.SceneUpdate") decoded = decodeScene(message);
  else decoded = message;
  decoded.logTime = Number(timestamp) * 1e-9;
  result.messages[channel.topic] = decoded;
  if (wanted.every((t) => result.messages[t])) {
    client.close();
    finish(0);
  }
});
