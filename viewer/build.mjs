// Bundles src/main.js (three.js, web-ifc and its wasm inlined) into one IIFE script that the
// viewer page inlines: ../service/export/viewer_assets/viewer.js. Deterministic: same lock file,
// same bytes. Licence texts of the bundled packages are kept at the end (legalComments).
import * as esbuild from "esbuild";
import { readFileSync, writeFileSync, mkdirSync } from "node:fs";

// VIEWER_OUT (a directory ending in /) writes elsewhere: the test that the committed bundle is current
const out = process.env.VIEWER_OUT ? new URL(`file://${process.env.VIEWER_OUT}`) : new URL("../service/export/viewer_assets/", import.meta.url);
mkdirSync(out, { recursive: true });
const result = await esbuild.build({
  entryPoints: ["src/main.js"],
  bundle: true,
  format: "iife",
  platform: "browser",
  target: ["es2020"],
  minify: true,
  legalComments: "eof",
  loader: { ".wasm": "binary" },
  external: ["fs", "path", "worker_threads", "crypto", "url", "module"],
  charset: "utf8",
  write: false,
  logLevel: "warning",
});
let js = result.outputFiles[0].text;
if (js.includes("</script")) js = js.replaceAll("</script", "<\\/script");
writeFileSync(new URL("viewer.js", out), js);
const licences = ["three/LICENSE", "web-ifc/LICENSE.md"].map((p) => `--- ${p} ---\n` + readFileSync(new URL(`node_modules/${p}`, import.meta.url), "utf8"));
writeFileSync(new URL("THIRD_PARTY_LICENSES.txt", out), "The viewer bundle viewer.js contains three.js (MIT) and web-ifc (MPL-2.0, source: the npm package web-ifc 0.0.78).\n\n" + licences.join("\n"));
console.log(`viewer.js: ${js.length} bytes`);
