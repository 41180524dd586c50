// Reads MCAP files with Foxglove's official TypeScript reader (@mcap/core's McapIndexedReader) and
// prints, as JSON, what tests/system/test_viewers.py compares with the Python side: per file the
// statistics, the message count per topic (counted by reading every message), the first and last
// log_time, the metadata records, the schemas, and the first /scene and /tf messages decoded by
// protobufjs from the file's own FileDescriptorSet.
//
// usage: node read_mcap.mjs FILE.mcap [FILE.mcap ...]

import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { decompress } from "fzstd";
import protobuf from "protobufjs";
import descriptor from "protobufjs/ext/descriptor/index.js";

function readableOf(handle) {
  return {
    size: async () => BigInt((await handle.stat()).size),
    read: async (offset, size) => {
      const buf = new Uint8Array(Number(size));
      await handle.read(buf, 0, Number(size), Number(offset));
      return buf;
    },
  };
}

function decoderOf(schema) {
  // the schema's data is a FileDescriptorSet: build the types from it, as Foxglove does
  const set = descriptor.FileDescriptorSet.decode(schema.data);
  const root = protobuf.Root.fromDescriptor(set);
  const type = root.lookupType(schema.name);
  return (data) => type.toObject(type.decode(data), { longs: String, enums: Number, defaults: true });
}

async function readFile(path) {
  const handle = await open(path, "r");
  try {
    const reader = await McapIndexedReader.Initialize({
      readable: readableOf(handle),
      decompressHandlers: { zstd: (buffer, size) => decompress(buffer, new Uint8Array(Number(size))) },
    });
    const topics = new Map([...reader.channelsById].map(([id, ch]) => [id, ch.topic]));
    const decoders = new Map();
    for (const [id, ch] of reader.channelsById) {
      const schema = reader.schemasById.get(ch.schemaId);
      if (ch.messageEncoding === "protobuf") decoders.set(id, decoderOf(schema));
    }
    const counts = {};
    const first = {};
    let minTime = null;
    let maxTime = null;
    let ordered = true;
    let last = null;
    for await (const msg of reader.readMessages()) {
      const topic = topics.get(msg.channelId);
      counts[topic] = (counts[topic] ?? 0) + 1;
      if (last !== null && msg.logTime < last) ordered = false;
      last = msg.logTime;
      if (minTime === null || msg.logTime < minTime) minTime = msg.logTime;
      if (maxTime === null || msg.logTime > maxTime) maxTime = msg.logTime;
      if ((topic === "/scene" || topic === "/tf") && !(topic in first)) {
        first[topic] = { log_time: String(msg.logTime), message: decoders.get(msg.channelId)(msg.data) };
      }
      if (topic === "/state" && !(topic in first)) {
        first[topic] = { log_time: String(msg.logTime), message: JSON.parse(new TextDecoder().decode(msg.data)) };
      }
    }
    const metadata = {};
    for await (const m of reader.readMetadata()) metadata[m.name] = Object.fromEntries(m.metadata);
    const s = reader.statistics;
    return {
      library: reader.header.library,
      message_count: String(s.messageCount),
      channel_message_counts: Object.fromEntries(
        [...s.channelMessageCounts].map(([id, n]) => [topics.get(id), String(n)])),
      counts,
      log_time_ordered: ordered,
      first_log_time: String(minTime),
      last_log_time: String(maxTime),
      schemas: Object.fromEntries([...reader.channelsById].map(([, ch]) => [ch.topic, reader.schemasById.get(ch.schemaId).name])),
      metadata,
      first,
    };
  } finally {
    await handle.close();
  }
}

const out = {};
for (const path of process.argv.slice(2)) out[path] = await readFile(path);
process.stdout.write(JSON.stringify(out));
