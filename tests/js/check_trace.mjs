// Reads a wh_rl trace with the TypeScript MCAP reader that Foxglove uses (@mcap/core, chunk
// CRCs checked, zstd from @mcap/support) and validates every message with ajv against the
// official Foxglove JSON schemas (@foxglove/schemas) or, for wh_rl's own topics, the schema
// stored in the file. Prints one JSON report on stdout for tests/test_trace.py.
//
//     node tests/js/check_trace.mjs FILE.mcap
import { createHash } from "node:crypto";
import { open } from "node:fs/promises";
import { createRequire } from "node:module";

import { McapIndexedReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers } from "@mcap/support";

const require = createRequire(import.meta.url);
const Ajv = require("ajv");
const foxglove = require("@foxglove/schemas/jsonschema");

const MAX_REPORTED = 5;

function officialSchema(name) {
  const short = name.startsWith("foxglove.") ? name.slice("foxglove.".length) : undefined;
  return short !== undefined ? foxglove[short] : undefined;
}

async function main(path) {
  const handle = await open(path, "r");
  try {
    const reader = await McapIndexedReader.Initialize({
      readable: new FileHandleReadable(handle),
      decompressHandlers: await loadDecompressHandlers(),
    });
    const ajv = new Ajv({ strict: false, allErrors: true });
    const decoder = new TextDecoder();
    const validators = new Map();
    const schemas = {};
    for (const [id, channel] of reader.channelsById) {
      const schema = reader.schemasById.get(channel.schemaId);
      const stored = JSON.parse(decoder.decode(schema.data));
      const official = officialSchema(schema.name);
      validators.set(id, ajv.compile(official ?? stored));
      schemas[channel.topic] = {
        name: schema.name,
        encoding: schema.encoding,
        messageEncoding: channel.messageEncoding,
        official: official !== undefined,
        stored,
      };
    }
    const counts = {};
    const digests = {};
    const invalid = [];
    let messages = 0;
    for await (const message of reader.readMessages({ validateCrcs: true })) {
      const topic = reader.channelsById.get(message.channelId).topic;
      const text = decoder.decode(message.data);
      counts[topic] = (counts[topic] ?? 0) + 1;
      (digests[topic] ??= createHash("sha256")).update(`${message.logTime}\n${text}\n`);
      messages += 1;
      let value;
      try {
        value = JSON.parse(text);
      } catch (error) {
        invalid.push({ topic, logTime: String(message.logTime), errors: [String(error)] });
        continue;
      }
      const validate = validators.get(message.channelId);
      if (!validate(value) && invalid.length < MAX_REPORTED) {
        invalid.push({ topic, logTime: String(message.logTime), errors: validate.errors });
      }
    }
    const metadata = {};
    for await (const record of reader.readMetadata()) {
      metadata[record.name] = Object.fromEntries(record.metadata);
    }
    const hex = Object.fromEntries(Object.entries(digests).map(([topic, hash]) => [topic, hash.digest("hex")]));
    process.stdout.write(
      JSON.stringify({
        profile: reader.header.profile,
        messages,
        statisticsMessageCount: String(reader.statistics?.messageCount),
        chunks: reader.chunkIndexes.length,
        compression: [...new Set(reader.chunkIndexes.map((chunk) => chunk.compression))],
        counts,
        digests: hex,
        schemas,
        invalid,
        metadata,
      }),
    );
  } finally {
    await handle.close();
  }
}

await main(process.argv[2]);
