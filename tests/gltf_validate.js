// Validate a glTF file with the Khronos glTF validator; prints its report as JSON.
// Usage: node tests/gltf_validate.js FILE.glb   (exit 0 whatever the report says)
const fs = require("fs");
const validator = require("gltf-validator");

const data = new Uint8Array(fs.readFileSync(process.argv[2]));
validator.validateBytes(data, { maxIssues: 100 })
  .then((report) => { process.stdout.write(JSON.stringify(report)); })
  .catch((error) => { process.stderr.write(String(error)); process.exit(1); });
