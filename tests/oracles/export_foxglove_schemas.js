// Writes every official Foxglove JSON schema of the @foxglove/schemas npm package as
// <out>/<Name>.json (e.g. CompressedImage.json), for the MCAP validation oracles.
// Usage: node export_foxglove_schemas.js <path to package/dist/jsonschema/index.js> <out dir>
const fs = require("fs");
const path = require("path");
const [, , src, out] = process.argv;
const schemas = require(path.resolve(src));
fs.mkdirSync(out, { recursive: true });
let n = 0;
for (const [name, schema] of Object.entries(schemas)) {
  if (schema && typeof schema === "object" && typeof schema.title === "string") {
    fs.writeFileSync(path.join(out, `${name}.json`), JSON.stringify(schema, null, 1));
    n += 1;
  }
}
console.log(`wrote ${n} schemas to ${out}`);
