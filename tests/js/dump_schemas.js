// Writes Foxglove's published JSON Schemas (from the @foxglove/schemas npm package) as
// one file per schema, <out>/<Name>.json, e.g. FrameTransform.json.
// Usage: node dump_schemas.js OUT_DIR
"use strict";
const fs = require("fs");
const path = require("path");
const schemas = require("@foxglove/schemas/jsonschema");

const out = process.argv[2];
if (!out) {
  console.error("usage: node dump_schemas.js OUT_DIR");
  process.exit(2);
}
fs.mkdirSync(out, { recursive: true });
for (const [name, schema] of Object.entries(schemas)) {
  fs.writeFileSync(path.join(out, `${name}.json`), JSON.stringify(schema, null, 1));
}
console.log(`${Object.keys(schemas).length} schemas written to ${out}`);
