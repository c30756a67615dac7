#!/usr/bin/env node
// Reads an MCAP log with Foxglove's own TypeScript libraries and prints what they see, as JSON.
//
// The file is read twice: by @mcap/core's indexed reader (summary, chunk and message indexes, the
// way Foxglove opens a file) and by its streaming reader (every record in file order, CRCs checked).
// Each channel's messages are decoded with @foxglove/rosmsg2-serialization from the ros2msg schema
// the file carries, parsed by @foxglove/rosmsg. Chunks are inflated with @foxglove/wasm-zstd and
// @foxglove/wasm-lz4, each bounded (--max-chunk-bytes) before it is inflated.
//
// Usage: node read_mcap.mjs FILE [--every] [--max-chunk-bytes N]
//   --every  list every message's log time and decoded fields, not only the first per topic.
// Exit status: 0 when both readers read the whole file and every message decoded, 1 otherwise
// (the JSON still says what was read), 2 for bad arguments or a file that cannot be opened.

import { createReadStream } from "node:fs";
import { open, readFile } from "node:fs/promises";
import { createHash } from "node:crypto";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import zstd from "@foxglove/wasm-zstd";
import lz4 from "@foxglove/wasm-lz4";

const PACKAGES = [
  "@mcap/core",
  "@foxglove/rosmsg",
  "@foxglove/rosmsg2-serialization",
  "@foxglove/cdr",
  "@foxglove/wasm-zstd",
  "@foxglove/wasm-lz4",
];
const POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2";
const SHORT_ARRAY = 64; // numeric arrays up to this length are listed, longer ones digested
const POINT_TYPES = { 1: "Int8", 2: "Uint8", 3: "Int16", 4: "Uint16", 5: "Int32", 6: "Uint32", 7: "Float32", 8: "Float64" };

function usage(message) {
  process.stderr.write(`read_mcap: ${message}\nusage: node read_mcap.mjs FILE [--every] [--max-chunk-bytes N]\n`);
  process.exit(2);
}

function parseArgs(argv) {
  const args = { file: undefined, every: false, maxChunkBytes: 32n * 1024n * 1024n };
  for (let i = 0; i < argv.length; i++) {
    const arg = argv[i];
    if (arg === "--every") args.every = true;
    else if (arg === "--max-chunk-bytes") {
      const value = argv[++i];
      if (!/^[0-9]+$/.test(value ?? "")) usage("--max-chunk-bytes takes a byte count");
      args.maxChunkBytes = BigInt(value);
    } else if (arg.startsWith("--")) usage(`unknown option ${arg}`);
    else if (args.file === undefined) args.file = arg;
    else usage("one file only");
  }
  if (args.file === undefined) usage("no file given");
  return args;
}

async function versions() {
  const out = {};
  for (const name of PACKAGES) {
    const url = new URL(`./node_modules/${name}/package.json`, import.meta.url);
    out[name] = JSON.parse(await readFile(url, "utf8")).version;
  }
  return out;
}

// Decompression handlers that refuse a chunk claiming more than `limit` bytes before inflating it.
function decompressHandlers(limit) {
  const bounded = (name, inflate) => (buffer, size) => {
    if (size > limit) throw new Error(`${name} chunk claims ${size} bytes, over the ${limit}-byte limit`);
    return inflate(buffer, Number(size));
  };
  return { zstd: bounded("zstd", zstd.decompress), lz4: bounded("lz4", lz4) };
}

function sha256(bytes) {
  return createHash("sha256").update(bytes).digest("hex");
}

// A decoded message as plain JSON: bigints as strings, byte arrays and long numeric arrays as
// {length, sha256}, NaN and infinities as strings (JSON has no such numbers).
function plain(value) {
  if (typeof value === "bigint") return value.toString();
  if (typeof value === "number") return Number.isFinite(value) ? value : String(value);
  if (ArrayBuffer.isView(value)) {
    const bytes = new Uint8Array(value.buffer, value.byteOffset, value.byteLength);
    if (value instanceof Uint8Array || value instanceof Int8Array || value.length > SHORT_ARRAY) {
      return { length: value.length, sha256: sha256(bytes) };
    }
    return Array.from(value, plain);
  }
  if (Array.isArray(value)) return value.map(plain);
  if (value !== null && typeof value === "object") {
    return Object.fromEntries(Object.entries(value).map(([k, v]) => [k, plain(v)]));
  }
  return value;
}

// The first point of a PointCloud2, by its fields, as a viewer reads it.
function firstPoint(cloud) {
  if (cloud.width * cloud.height === 0) return null;
  const view = new DataView(cloud.data.buffer, cloud.data.byteOffset, cloud.data.byteLength);
  const point = {};
  for (const field of cloud.fields) {
    const type = POINT_TYPES[field.datatype];
    if (type === undefined) throw new Error(`PointField ${field.name}: datatype ${field.datatype}`);
    point[field.name] = plain(view[`get${type}`](field.offset, !cloud.is_bigendian));
  }
  return point;
}

function summarise(schemaName, message) {
  const out = plain(message);
  if (schemaName === POINT_CLOUD2) out.first_point = firstPoint(message);
  return out;
}

class Topic {
  constructor(channel, schema) {
    this.name = channel.topic;
    this.entry = {
      schema: schema?.name ?? "",
      schema_encoding: schema?.encoding ?? "",
      message_encoding: channel.messageEncoding,
      metadata: Object.fromEntries(channel.metadata),
      count: 0,
      stream_count: 0,
      decode_errors: [],
      trailing_bytes: 0,
      log_times: [],
      messages: [],
    };
    try {
      if (schema?.encoding !== "ros2msg" || channel.messageEncoding !== "cdr") {
        throw new Error(`not ros2msg/cdr: ${schema?.encoding}/${channel.messageEncoding}`);
      }
      const text = new TextDecoder("utf-8", { fatal: true }).decode(schema.data);
      this.reader = new MessageReader(parse(text, { ros2: true }));
    } catch (err) {
      this.entry.schema_error = String(err?.message ?? err);
    }
  }

  add(message, every) {
    const entry = this.entry;
    entry.count += 1;
    if (every || entry.count === 1) entry.log_times.push(message.logTime.toString());
    if (this.reader === undefined) return;
    try {
      const decoded = this.reader.readMessage(message.data);
      if (this.reader.lastReadHadTrailingBytes()) entry.trailing_bytes += 1;
      if (every || entry.messages.length === 0) entry.messages.push(summarise(entry.schema, decoded));
    } catch (err) {
      if (entry.decode_errors.length < 10) entry.decode_errors.push(`${message.logTime}: ${err?.message ?? err}`);
    }
  }
}

async function readIndexed(path, handlers, every) {
  const handle = await open(path, "r");
  try {
    const size = BigInt((await handle.stat()).size);
    const readable = {
      size: async () => size,
      read: async (offset, length) => {
        if (offset + length > size) throw new Error(`read past the end: ${offset}+${length} > ${size}`);
        const buffer = new Uint8Array(Number(length));
        await handle.read(buffer, 0, buffer.length, Number(offset));
        return buffer;
      },
    };
    const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers: handlers });
    const topics = new Map();
    for (const channel of reader.channelsById.values()) {
      topics.set(channel.id, new Topic(channel, reader.schemasById.get(channel.schemaId)));
    }
    for await (const message of reader.readMessages({ validateCrcs: true })) {
      const topic = topics.get(message.channelId);
      if (topic === undefined) throw new Error(`message on unknown channel ${message.channelId}`);
      topic.add(message, every);
    }
    const statistics = reader.statistics;
    return {
      header: reader.header,
      statistics: statistics && {
        message_count: statistics.messageCount.toString(),
        chunk_count: statistics.chunkCount,
        channel_message_counts: Object.fromEntries(
          [...statistics.channelMessageCounts].map(([id, n]) => [reader.channelsById.get(id)?.topic ?? String(id), n.toString()]),
        ),
      },
      chunk_compression: [...new Set(reader.chunkIndexes.map((c) => c.compression))],
      metadata: reader.metadataIndexes.map((m) => m.name),
      topics,
    };
  } finally {
    await handle.close();
  }
}

// Every record in file order; returns messages per topic and whether the footer was reached.
async function readStream(path, handlers) {
  const reader = new McapStreamReader({ decompressHandlers: handlers, validateCrcs: true });
  const channels = new Map();
  const counts = {};
  for await (const piece of createReadStream(path, { highWaterMark: 1 << 20 })) {
    reader.append(piece);
    for (let record; (record = reader.nextRecord()); ) {
      if (record.type === "Channel") channels.set(record.id, record.topic);
      else if (record.type === "Message") {
        const topic = channels.get(record.channelId);
        if (topic === undefined) throw new Error(`message before its channel ${record.channelId}`);
        counts[topic] = (counts[topic] ?? 0) + 1;
      }
    }
  }
  return { counts, done: reader.done() };
}

async function main() {
  const args = parseArgs(process.argv.slice(2));
  await Promise.all([zstd.isLoaded, lz4.isLoaded]);
  const handlers = decompressHandlers(args.maxChunkBytes);
  const report = { file: args.file, readers: await versions(), node: process.version, errors: [] };
  let ok = true;
  try {
    const indexed = await readIndexed(args.file, handlers, args.every);
    report.profile = indexed.header.profile;
    report.library = indexed.header.library;
    report.statistics = indexed.statistics;
    report.chunk_compression = indexed.chunk_compression;
    report.metadata = indexed.metadata;
    report.topics = {};
    for (const topic of indexed.topics.values()) {
      if (topic.name in report.topics) report.errors.push(`two channels on topic ${topic.name}`);
      report.topics[topic.name] = topic.entry;
    }
  } catch (err) {
    if (err?.code === "ENOENT" || err?.code === "EACCES") usage(`${args.file}: ${err.message}`);
    report.errors.push(`indexed reader: ${err?.message ?? err}`);
    ok = false;
  }
  try {
    const stream = await readStream(args.file, handlers);
    report.stream_complete = stream.done;
    for (const [topic, n] of Object.entries(stream.counts)) {
      if (report.topics?.[topic]) report.topics[topic].stream_count = n;
      else report.errors.push(`streaming reader: topic ${topic} not in the summary`);
    }
    ok &&= stream.done;
  } catch (err) {
    report.errors.push(`streaming reader: ${err?.message ?? err}`);
    ok = false;
  }
  for (const entry of Object.values(report.topics ?? {})) {
    ok &&= entry.schema_error === undefined && entry.decode_errors.length === 0;
  }
  process.stdout.write(`${JSON.stringify(report, null, process.stdout.isTTY ? 1 : undefined)}\n`);
  process.exitCode = ok && report.errors.length === 0 ? 0 : 1;
}

await main();
