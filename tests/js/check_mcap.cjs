// Read an MCAP file with @mcap/core (indexed reader, CRCs validated) and decode every
// ros2msg/cdr message with Foxglove's own decoder; print one JSON summary on stdout.
// Usage: node check_mcap.cjs FILE.mcap     Exit code 1 (message on stderr) on any error.
"use strict";
const fs = require("node:fs/promises");
const { McapIndexedReader } = require("@mcap/core");
const { FileHandleReadable } = require("@mcap/nodejs");
const { loadDecompressHandlers } = require("@mcap/support");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");

async function main(path) {
  const handle = await fs.open(path, "r");
  try {
    const reader = await McapIndexedReader.Initialize({
      readable: new FileHandleReadable(handle),
      decompressHandlers: await loadDecompressHandlers(),
    });
    const decoders = new Map();
    for (const [id, channel] of reader.channelsById) {
      const schema = reader.schemasById.get(channel.schemaId);
      if (schema && schema.encoding === "ros2msg" && channel.messageEncoding === "cdr") {
        const text = new TextDecoder().decode(schema.data);
        decoders.set(id, new MessageReader(parse(text, { ros2: true })));
      }
    }
    const topics = {};
    for await (const message of reader.readMessages({ validateCrcs: true })) {
      const channel = reader.channelsById.get(message.channelId);
      const entry = (topics[channel.topic] ??= { count: 0, sequences_ok: true, last_sequence: 0, fields: {}, first_log_time: String(message.logTime), names: [] });
      entry.count += 1;
      if (message.sequence !== entry.last_sequence + 1) entry.sequences_ok = false;
      entry.last_sequence = message.sequence;
      entry.last_log_time = String(message.logTime);
      const decoder = decoders.get(message.channelId);
      if (!decoder) continue;
      const value = decoder.readMessage(message.data);
      for (const [key, field] of Object.entries(value)) {
        if (typeof field === "number") entry.fields[key] = (entry.fields[key] ?? 0) + (Number.isNaN(field) ? 0 : field);
        else if (typeof field === "bigint") entry.fields[key] = (entry.fields[key] ?? 0) + Number(field);
      }
      if (typeof value.name === "string") entry.names.push(value.name);
    }
    const metadata = [];
    for await (const record of reader.readMetadata()) metadata.push(record.name);
    const attachments = [];
    for await (const record of reader.readAttachments({ validateCrcs: true })) attachments.push(record.name);
    return { topics, metadata, attachments, chunks: reader.chunkIndexes.length };
  } finally {
    await handle.close();
  }
}

main(process.argv[2]).then(
  (summary) => process.stdout.write(JSON.stringify(summary) + "\n"),
  (error) => {
    process.stderr.write(`check_mcap: ${error && error.stack ? error.stack : error}\n`);
    process.exit(1);
  },
);
