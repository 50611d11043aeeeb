// Prints the official Foxglove JSON schemas named on the command line (from the npm package
// @foxglove/schemas, e.g. `Grid SceneUpdate Log`) as one JSON object, and checks that ajv
// compiles each of them (the validator tests/js/check_trace.mjs uses).
//
//     node tests/js/foxglove_schemas.mjs Grid SceneUpdate Log
import { createRequire } from "node:module";

const require = createRequire(import.meta.url);
const Ajv = require("ajv");
const foxglove = require("@foxglove/schemas/jsonschema");

const ajv = new Ajv({ strict: false });
const out = {};
for (const name of process.argv.slice(2)) {
  const schema = foxglove[name];
  if (schema === undefined) {
    throw new Error(`@foxglove/schemas has no schema ${name}`);
  }
  ajv.compile(schema);
  out[name] = schema;
}
process.stdout.write(JSON.stringify(out));
