// Validate glTF files with the Khronos glTF validator and print its JSON report.
//
// Usage: node tests/gltf_validate.js FILE.glb [FILE2.glb ...]
// Prints one JSON array of reports (the validator's own report objects, one per file) on stdout.
// The `gltf-validator` npm package is looked up in $GLTF_VALIDATOR_PREFIX, then .ci/node and
// tools/ of this repository (install: npm install --prefix .ci/node gltf-validator).
// Exit codes: 0 reports printed, 2 usage, 3 validator package not installed, 4 a file could
// not be read or the validator refused it.
'use strict';
const fs = require('fs');
const path = require('path');

const repo = path.resolve(__dirname, '..');
const prefixes = [process.env.GLTF_VALIDATOR_PREFIX, path.join(repo, '.ci', 'node'),
  path.join(repo, 'tools'), repo].filter(Boolean);

let validator;
try {
  validator = require(require.resolve('gltf-validator', { paths: prefixes }));
} catch (e) {
  console.error('gltf-validator is not installed (looked in ' + prefixes.join(', ') +
    '); install it with: npm install --prefix .ci/node gltf-validator');
  process.exit(3);
}

const files = process.argv.slice(2);
if (files.length === 0) {
  console.error('usage: node tests/gltf_validate.js FILE.glb [FILE.glb ...]');
  process.exit(2);
}

(async () => {
  const reports = [];
  for (const f of files) {
    let bytes;
    try {
      bytes = new Uint8Array(fs.readFileSync(f));
    } catch (e) {
      console.error(f + ': cannot read (' + e.message + ')');
      process.exit(4);
    }
    try {
      const report = await validator.validateBytes(bytes, { uri: path.basename(f), maxIssues: 200 });
      reports.push(report);
    } catch (e) {
      console.error(f + ': the validator refused the file (' + e + ')');
      process.exit(4);
    }
  }
  process.stdout.write(JSON.stringify(reports) + '\n');
})();
