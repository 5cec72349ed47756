// Run the Khronos glTF validator (npm package `gltf-validator`) on files.
//
// Usage: node tests/tools/validate_gltf.mjs FILE [FILE ...]
// Prints one JSON array of validation reports (in argument order) on stdout.
// External resources are never loaded: a file that needs one is reported by the
// validator as an issue, which is what we want for the "self-contained GLB" contract.
import { readFileSync } from "node:fs";
import { basename } from "node:path";
import validator from "gltf-validator";

const files = process.argv.slice(2);
const reports = [];
for (const file of files) {
  const bytes = new Uint8Array(readFileSync(file));
  try {
    const report = await validator.validateBytes(bytes, {
      uri: basename(file),
      maxIssues: 200,
      externalResourceFunction: (uri) =>
        Promise.reject(new Error(`external resource ${uri} refused`)),
    });
    reports.push(report);
  } catch (err) {
    // the validator could not even detect the format: report it as one error
    reports.push({
      uri: basename(file),
      issues: {
        numErrors: 1, numWarnings: 0, numInfos: 0, numHints: 0,
        messages: [{ code: "UNREADABLE", message: String(err), severity: 0 }],
      },
    });
  }
}
process.stdout.write(JSON.stringify(reports));
