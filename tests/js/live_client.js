#!/usr/bin/env node
// A real Foxglove WebSocket client for the NRV live server tests (tests/test_live.py):
// Foxglove's own protocol client (@foxglove/ws-protocol) over the `ws` WebSocket, subscribed to
// every channel the server advertises, decoding every message with @foxglove/rosmsg +
// @foxglove/rosmsg2-serialization against the schema the channel advertises (ros2msg, cdr).
// None of the project's code is used.
//
//   node live_client.js URL [--connect-timeout-s S] [--timeout-s S] [--out FILE]
//
// Connects (retrying until --connect-timeout-s), subscribes to every channel as it is
// advertised, and runs until the server closes the connection (or --timeout-s). Then prints
// one JSON object: the channels, messages and decode errors per topic, the last decoded
// message per topic, the first/last message timestamps, the messages/s received.
"use strict";

const fs = require("fs");
const WebSocket = require("ws");
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");

const argv = process.argv.slice(2);
const url = argv[0];
function opt(name, dflt) {
  const i = argv.indexOf(name);
  return i >= 0 ? argv[i + 1] : dflt;
}
const connectTimeoutS = Number(opt("--connect-timeout-s", "30"));
const timeoutS = Number(opt("--timeout-s", "300"));
const outFile = opt("--out", null);
if (!url) {
  console.error("usage: node live_client.js ws://HOST:PORT [--connect-timeout-s S] [--timeout-s S] [--out FILE]");
  process.exit(2);
}

const result = {
  url,
  subprotocol: null,
  serverInfo: null,
  channels: {},        // topic -> {id, schemaName, encoding, schemaEncoding, schema}
  counts: {},          // topic -> messages received
  decodeErrors: {},    // topic -> count
  firstError: null,
  last: {},            // topic -> last decoded message
  firstTimeNs: {},     // topic -> first message timestamp [ns] (string)
  lastTimeNs: {},
  serverTimes: 0,
  lastServerTimeNs: null,
  messages: 0,
  stateGaps: 0,        // breaks in /nrv/vehicle_state seq
  firstGaps: [],       // [last seq before, seq after, timestamp]
  bytes: 0,
  connectedAt: null,
  firstMessageAt: null,
  lastMessageAt: null,
  closedBy: null,
  errors: [],
  statusMessages: [],  // the server's status messages (warnings/errors), first 20
};
const byId = new Map();    // channel id -> {topic, reader}
const subs = new Map();    // subscription id -> channel id
let done = false;

function plain(v) {
  if (typeof v === "bigint") return Number(v);
  if (ArrayBuffer.isView(v)) return Array.from(v, plain);
  if (Array.isArray(v)) return v.map(plain);
  if (v && typeof v === "object") {
    const o = {};
    for (const [k, x] of Object.entries(v)) o[k] = plain(x);
    return o;
  }
  return v;
}

function finish(why) {
  if (done) return;
  done = true;
  result.closedBy = why;
  const span = result.firstMessageAt && result.lastMessageAt ? (result.lastMessageAt - result.firstMessageAt) / 1000 : 0;
  result.receiveSpanS = span;
  result.messagesPerS = span > 0 ? result.messages / span : null;
  const text = JSON.stringify(result);
  if (outFile) fs.writeFileSync(outFile, text);
  process.stdout.write(text + "\n", () => process.exit(0));
}

function connect(t0) {
  // foxglove-sdk 0.30 accepts only "foxglove.sdk.v1"; ws-protocol 0.8 names "foxglove.websocket.v1":
  // offer both (the server picks the one it speaks).
  const ws = new WebSocket(url, ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
  let opened = false;
  ws.on("error", (err) => {
    if (!opened) {
      if (Date.now() - t0 < connectTimeoutS * 1000) {
        setTimeout(() => connect(t0), 100);
      } else {
        result.errors.push(`connect: ${err.message}`);
        finish("connect-timeout");
      }
    }
  });
  ws.on("open", () => {
    opened = true;
    result.connectedAt = Date.now();
    result.subprotocol = ws.protocol;
    const client = new FoxgloveClient({ ws });
    client.on("error", (err) => result.errors.push(String(err && err.message ? err.message : err)));
    client.on("serverInfo", (info) => { result.serverInfo = info; });
    client.on("status", (st) => { if (result.statusMessages.length < 20) result.statusMessages.push(st); });
    client.on("advertise", (channels) => {
      for (const ch of channels) {
        result.channels[ch.topic] = {
          id: ch.id, schemaName: ch.schemaName, encoding: ch.encoding,
          schemaEncoding: ch.schemaEncoding, schema: ch.schema,
        };
        let reader = null;
        try {
          reader = new MessageReader(parse(ch.schema, { ros2: true }));
        } catch (err) {
          result.errors.push(`schema ${ch.topic}: ${err.message}`);
        }
        byId.set(ch.id, { topic: ch.topic, reader });
        result.counts[ch.topic] = result.counts[ch.topic] || 0;
        subs.set(client.subscribe(ch.id), ch.id);
      }
      process.stderr.write(`subscribed ${subs.size}\n`);   // progress for the test driver
    });
    client.on("time", (ev) => { result.serverTimes += 1; result.lastServerTimeNs = String(ev.timestamp); });
    client.on("message", ({ subscriptionId, timestamp, data }) => {
      const ch = byId.get(subs.get(subscriptionId));
      if (!ch) return;
      const now = Date.now();
      if (result.firstMessageAt === null) result.firstMessageAt = now;
      result.lastMessageAt = now;
      result.messages += 1;
      result.bytes += data.byteLength;
      result.counts[ch.topic] += 1;
      if (!(ch.topic in result.firstTimeNs)) result.firstTimeNs[ch.topic] = String(timestamp);
      result.lastTimeNs[ch.topic] = String(timestamp);
      try {
        const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
        const m = ch.reader.readMessage(bytes);
        result.last[ch.topic] = m;
        if (ch.topic === "/nrv/vehicle_state" && m && m.seq !== undefined) {
          // gaps in the state sequence (uint64: a BigInt) = states the live server never got
          const seq = Number(m.seq);
          if (ch.lastSeq !== undefined && seq !== ch.lastSeq + 1) {
            result.stateGaps += 1;
            if (result.firstGaps.length < 10) result.firstGaps.push([ch.lastSeq, seq, String(timestamp)]);
          }
          ch.lastSeq = seq;
        }
      } catch (err) {
        result.decodeErrors[ch.topic] = (result.decodeErrors[ch.topic] || 0) + 1;
        if (!result.firstError) result.firstError = `${ch.topic}: ${err.message}`;
      }
    });
    client.on("close", () => {
      for (const [k, v] of Object.entries(result.last)) result.last[k] = plain(v);
      finish("server");
    });
  });
}

setTimeout(() => {
  for (const [k, v] of Object.entries(result.last)) result.last[k] = plain(v);
  finish("timeout");
}, timeoutS * 1000);
process.on("SIGTERM", () => {
  for (const [k, v] of Object.entries(result.last)) result.last[k] = plain(v);
  finish("sigterm");
});
connect(Date.now());
