// A Foxglove WebSocket protocol client (@foxglove/ws-protocol over ws) for the tests of
// `morduc-client foxglove`: it subscribes to the topics named, counts what arrives, and
// publishes geometry_msgs/msg/Twist on /cmd_vel as told, then prints one JSON report.
//
//   node client.js ws://127.0.0.1:8765 SECONDS /scan,/odom,... [STEPS]
//
// STEPS is a comma-separated list of "json:<linear.x>:<angular.z>" or "cdr:..." Twists, one
// a second from the first second on; "json:0.2:0*5" sends five at once. The report: the server's info, every advertised
// channel, per subscribed topic its message count, first and last receive times (ms) and
// its first and last messages (base64 CDR), and every /motion message (base64).
"use strict";
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");

const [url, seconds, topicList, stepList] = process.argv.slice(2);
const wanted = new Set(topicList.split(","));
const steps = stepList ? stepList.split(",").filter((s) => s) : [];
// foxglove-sdk servers speak foxglove.sdk.v1 beside the protocol's own subprotocol
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
const report = { serverInfo: null, channels: [], topics: {}, motion: [], errors: [] };
const bySubscription = new Map();
let cmdJson = null;
let cmdCdr = null;

function cdrTwist(linearX, angularZ) {
  const buffer = new ArrayBuffer(4 + 6 * 8);
  const view = new DataView(buffer);
  view.setUint8(1, 1); // CDR_LE encapsulation: 00 01 00 00
  const values = [linearX, 0, 0, 0, 0, angularZ];
  values.forEach((v, i) => view.setFloat64(4 + 8 * i, v, true));
  return new Uint8Array(buffer);
}

function send(spec) {
  const [step, times] = spec.split("*");
  for (let i = 0; i < Number(times || 1); i += 1) {
    sendOne(step);
  }
}

function sendOne(step) {
  const [encoding, linear, angular] = step.split(":");
  const x = Number(linear);
  const z = Number(angular);
  if (encoding === "json") {
    const twist = { linear: { x, y: 0, z: 0 }, angular: { x: 0, y: 0, z } };
    client.sendMessage(cmdJson, new TextEncoder().encode(JSON.stringify(twist)));
  } else {
    client.sendMessage(cmdCdr, cdrTwist(x, z));
  }
}

client.on("serverInfo", (info) => {
  report.serverInfo = info;
  cmdJson = client.advertise({ topic: "/cmd_vel", encoding: "json", schemaName: "geometry_msgs/msg/Twist" });
  cmdCdr = client.advertise({ topic: "/cmd_vel", encoding: "cdr", schemaName: "geometry_msgs/msg/Twist" });
  steps.forEach((step, i) => setTimeout(() => send(step), 1000 * (i + 1)));
});
client.on("advertise", (channels) => {
  for (const channel of channels) {
    report.channels.push({
      topic: channel.topic,
      encoding: channel.encoding,
      schemaName: channel.schemaName,
      schemaEncoding: channel.schemaEncoding,
    });
    if (wanted.has(channel.topic) || channel.topic === "/motion") {
      bySubscription.set(client.subscribe(channel.id), channel.topic);
    }
  }
});
client.on("message", (event) => {
  const topic = bySubscription.get(event.subscriptionId);
  const data = Buffer.from(event.data.buffer, event.data.byteOffset, event.data.byteLength);
  if (topic === "/motion") {
    report.motion.push(data.toString("base64"));
  }
  if (!wanted.has(topic)) {
    return;
  }
  const now = Date.now();
  const seen = report.topics[topic] || { count: 0, first_ms: now, first: data.toString("base64") };
  seen.count += 1;
  seen.last_ms = now;
  seen.last = data.toString("base64");
  report.topics[topic] = seen;
});
client.on("error", (error) => report.errors.push(String(error)));
setTimeout(() => {
  client.close();
  process.stdout.write(JSON.stringify(report) + "\n");
  setTimeout(() => process.exit(0), 100);
}, 1000 * Number(seconds));
