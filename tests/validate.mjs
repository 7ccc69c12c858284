// Validate one glTF 2.0 file (.glb or .gltf) with the Khronos glTF-Validator and print the
// report as JSON on stdout.
//
//   node tests/validate.mjs FILE [MAX_ISSUES]
//
// The validator is the npm package `gltf-validator`, resolved from this script's folder
// upwards (the project's node_modules, installed by `make validator`). External resources
// (.bin buffers, image files) are read relative to FILE. Exit status: 0 with a report
// (whatever it contains), 2 when the file or the validator could not be used at all.

import { createRequire } from "node:module";
import fs from "node:fs";
import path from "node:path";

const require = createRequire(import.meta.url);

function fail(message) {
  process.stderr.write(`validate.mjs: ${message}\n`);
  process.exit(2);
}

const file = process.argv[2];
if (!file) fail("usage: node tests/validate.mjs FILE [MAX_ISSUES]");
const maxIssues = process.argv[3] === undefined ? 100 : Number(process.argv[3]);

let validator;
try {
  validator = require("gltf-validator");
} catch (err) {
  fail(`cannot load the npm package gltf-validator (run \`make validator\`): ${err.message}`);
}

let bytes;
try {
  bytes = fs.readFileSync(file);
} catch (err) {
  fail(`cannot read ${file}: ${err.message}`);
}

const folder = path.dirname(path.resolve(file));
const externalResourceFunction = (uri) =>
  new Promise((resolve, reject) => {
    fs.readFile(path.resolve(folder, decodeURIComponent(uri)), (err, data) => {
      if (err) reject(err.toString());
      else resolve(new Uint8Array(data));
    });
  });

validator
  .validateBytes(new Uint8Array(bytes), {
    uri: path.basename(file),
    maxIssues,
    writeTimestamp: false,
    externalResourceFunction,
  })
  .then(
    (report) => process.stdout.write(JSON.stringify(report) + "\n"),
    (err) => fail(`the validator rejected ${file}: ${err}`),
  );
