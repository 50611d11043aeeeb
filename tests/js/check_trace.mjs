// Reads a wh_rl trace with the TypeScript MCAP reader that Foxglove uses (@mcap/core, chunk
// CRCs checked, zstd from @mcap/support) and validates every message with ajv against the
// official Foxglove JSON schemas (@foxglove/schemas) or, for wh_rl's own topics, the schema
// stored in the file. Protobuf messages (foxglove-sdk) are decoded with protobufjs from the
// FileDescriptorSet the file stores, into the JSON shape (times as {sec, nsec}, enums as
// numbers, bytes as base64), and their fields are compared with the official schema's.
// Prints one JSON report on stdout for tests/traces/test_trace.py.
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
const protobuf = require("protobufjs");
const descriptor = require("protobufjs/ext/descriptor");

const MAX_REPORTED = 5;

// A decoded protobuf message as the JSON schemas describe it.
function asJson(value) {
  if (Array.isArray(value)) return value.map(asJson);
  if (value === null || typeof value !== "object") return value;
  const keys = Object.keys(value);
  if (keys.length === 2 && keys.includes("seconds") && keys.includes("nanos")) {
    return { sec: Number(value.seconds), nsec: value.nanos };
  }
  return Object.fromEntries(keys.map((key) => [key, asJson(value[key])]));
}

function protobufDecoder(schema) {
  const root = protobuf.Root.fromDescriptor(descriptor.FileDescriptorSet.decode(schema.data));
  const type = root.lookupType(schema.name);
  const options = { longs: Number, enums: Number, bytes: String, defaults: true, arrays: true };
  return { fields: Object.keys(type.fields), decode: (data) => asJson(type.toObject(type.decode(data), options)) };
}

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
    const decoders = new Map();
    const schemas = {};
    for (const [id, channel] of reader.channelsById) {
      const schema = reader.schemasById.get(channel.schemaId);
      const official = officialSchema(schema.name);
      const proto = schema.encoding === "protobuf" ? protobufDecoder(schema) : undefined;
      const stored = proto ? { protobufFields: proto.fields } : JSON.parse(decoder.decode(schema.data));
      validators.set(id, ajv.compile(official ?? stored));
      decoders.set(id, proto ? proto.decode : (data) => JSON.parse(decoder.decode(data)));
      schemas[channel.topic] = {
        name: schema.name,
        encoding: schema.encoding,
        messageEncoding: channel.messageEncoding,
        official: official !== undefined,
        officialFields: official ? Object.keys(official.properties) : undefined,
        stored,
      };
    }
    const counts = {};
    const digests = {};
    const invalid = [];
    let messages = 0;
    for await (const message of reader.readMessages({ validateCrcs: true })) {
      const topic = reader.channelsById.get(message.channelId).topic;
      counts[topic] = (counts[topic] ?? 0) + 1;
      (digests[topic] ??= createHash("sha256")).update(`${message.logTime}\n`).update(message.data).update("\n");
      messages += 1;
      let value;
      try {
        value = decoders.get(message.channelId)(message.data);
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
