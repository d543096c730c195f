// Run the ORIGINAL TF.js graph model (unpatched json + bin) with the TF.js runtime itself
// (@tensorflow/tfjs, pure-JS "cpu" backend, no native binaries) on raw 192x192x3 RGB8 inputs.
// usage: node run_tfjs.mjs <dir with movenet-lightning.json/.bin> <out.json> <raw.rgb>=<key> ...
import * as tf from '@tensorflow/tfjs';
import fs from 'fs';
import path from 'path';

const [dir, out, ...pairs] = process.argv.slice(2);
await tf.setBackend('cpu');
const modelJson = JSON.parse(fs.readFileSync(path.join(dir, 'movenet-lightning.json'), 'utf8'));
const bins = modelJson.weightsManifest.flatMap((g) => g.paths.map((p) => fs.readFileSync(path.join(dir, p))));
const buf = Buffer.concat(bins);
const handler = {
  load: async () => ({
    modelTopology: modelJson.modelTopology,
    weightSpecs: modelJson.weightsManifest.flatMap((g) => g.weights),
    weightData: buf.buffer.slice(buf.byteOffset, buf.byteOffset + buf.byteLength),
    format: modelJson.format, generatedBy: modelJson.generatedBy, convertedBy: modelJson.convertedBy,
    signature: modelJson.signature,
  }),
};
const model = await tf.loadGraphModel(handler);
const result = { _version: `@tensorflow/tfjs ${tf.version.tfjs}, backend ${tf.getBackend()}` };
for (const p of pairs) {
  const [file, key] = p.split('=');
  const raw = fs.readFileSync(file);
  const x = tf.tensor(Int32Array.from(raw), [1, 192, 192, 3], 'int32');
  const y = model.execute(x);
  result[key] = Array.from(await y.data());
  x.dispose(); y.dispose();
}
fs.writeFileSync(out, JSON.stringify(result));
console.log('wrote', out, result._version);
