// Runs the Khronos glTF validator on each file given; prints one JSON line per file.
// Usage: node validate_gltf.js NODE_MODULES_DIR FILE...
const path = require('path');
const validator = require(path.join(process.argv[2], 'gltf-validator'));
const fs = require('fs');
(async () => {
  for (const f of process.argv.slice(3)) {
    const r = await validator.validateBytes(new Uint8Array(fs.readFileSync(f)));
    const messages = r.issues.messages.map(m => `${m.severity} ${m.code} ${m.pointer || ''} ${m.message}`);
    console.log(JSON.stringify({ file: f, errors: r.issues.numErrors, warnings: r.issues.numWarnings, infos: r.issues.numInfos, messages }));
  }
})().catch(e => { console.error(e); process.exit(2); });
