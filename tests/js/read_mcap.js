// Reads a walkassist MCAP file with @mcap/core, the TypeScript reader Foxglove uses,
// both indexed (summary, chunk and message indexes) and streaming (record by record,
// as for a truncated file), with CRCs validated, and decodes every JSON message as
// Foxglove does (TextDecoder + JSON.parse). Prints one JSON object on stdout.
// Usage: node read_mcap.js FILE.mcap [--stream-only | --indexed-only]
"use strict";
const fs = require("fs");
const crypto = require("crypto");
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");
const fzstd = require("fzstd");

const decompressHandlers = {
  zstd: (buffer, decompressedSize) => fzstd.decompress(buffer, new Uint8Array(Number(decompressedSize))),
};
const decoder = new TextDecoder();

function tally(out, topic, message) {
  const t = (out.topics[topic] ??= { count: 0, first: null, last: null, sha256: crypto.createHash("sha256") });
  t.count += 1;
  const time = message.logTime.toString();
  if (t.first === null) t.first = time;
  t.last = time;
  t.sha256.update(message.data);
  JSON.parse(decoder.decode(message.data)); // throws on NaN, bad UTF-8, ...
  out.messages += 1;
}

function finish(out) {
  for (const t of Object.values(out.topics)) t.sha256 = t.sha256.digest("hex");
  return out;
}

async function indexed(path) {
  const fd = await fs.promises.open(path, "r");
  try {
    const readable = {
      size: async () => BigInt((await fd.stat()).size),
      read: async (offset, size) => {
        const buf = new Uint8Array(Number(size));
        await fd.read(buf, 0, Number(size), Number(offset));
        return buf;
      },
    };
    const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
    const out = { topics: {}, messages: 0, metadata: [], schemas: {}, chunks: reader.chunkIndexes.length };
    for (const ch of reader.channelsById.values()) {
      const schema = reader.schemasById.get(ch.schemaId);
      out.schemas[ch.topic] = schema ? schema.name : "";
    }
    let previous = -1n;
    for await (const message of reader.readMessages({ validateCrcs: true })) {
      if (message.logTime < previous) throw new Error("messages out of log-time order");
      previous = message.logTime;
      tally(out, reader.channelsById.get(message.channelId).topic, message);
    }
    for await (const m of reader.readMetadata()) out.metadata.push(m.name);
    out.statistics = reader.statistics ? { messageCount: Number(reader.statistics.messageCount),
                                            chunkCount: reader.statistics.chunkCount } : null;
    return finish(out);
  } finally {
    await fd.close();
  }
}

function streaming(path) {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  const out = { topics: {}, messages: 0, metadata: [], chunks: 0, done: false };
  const channels = new Map();
  const data = fs.readFileSync(path);
  // feed in pieces, as a network stream would
  for (let offset = 0; offset < data.length; offset += 65536) {
    reader.append(data.subarray(offset, offset + 65536));
    for (let record; (record = reader.nextRecord()); ) {
      if (record.type === "Channel") channels.set(record.id, record.topic);
      else if (record.type === "Message") tally(out, channels.get(record.channelId), record);
      else if (record.type === "Metadata") out.metadata.push(record.name);
    }
  }
  out.done = reader.done();
  out.bytesRemaining = reader.bytesRemaining();
  return finish(out);
}

async function main() {
  const path = process.argv[2];
  if (!path) {
    console.error("usage: node read_mcap.js FILE.mcap [--stream-only | --indexed-only]");
    process.exit(2);
  }
  const result = {};
  if (!process.argv.includes("--indexed-only")) result.streaming = streaming(path);
  if (!process.argv.includes("--stream-only")) result.indexed = await indexed(path);
  process.stdout.write(JSON.stringify(result));
}

main().catch((err) => {
  console.error(err && err.stack ? err.stack : String(err));
  process.exit(1);
});
