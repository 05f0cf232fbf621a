// The hbim-symmetry viewer page (issue 10): the model.ifc embedded in the page is read and
// meshed by web-ifc, drawn by three.js; walls are coloured by a chosen property of the HBIM
// set with the export's colour map and a legend in physical units, and a click on a wall or
// an axis shows its properties with their sigmas (the <set>Uncertainty set). Everything the
// page needs is inside it: no network.
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import * as WebIFC from "web-ifc";
import wasmBytes from "web-ifc/web-ifc.wasm";

const DZ = ["EdgeDepthDeviationBottomLeft", "EdgeDepthDeviationBottomRight", "EdgeDepthDeviationTopLeft",
  "EdgeDepthDeviationTopRight"];
const UNIT = { IFCLENGTHMEASURE: "m", IFCPOSITIVELENGTHMEASURE: "m", IFCPLANEANGLEMEASURE: "\u00b0",
  IFCRATIOMEASURE: "", IFCNORMALISEDRATIOMEASURE: "" };
const config = JSON.parse(document.getElementById("hbim-config").textContent);
// the page's writer (service/export/viewer.py) says which property the walls start coloured
// by, and how translucent an imputed wall is: the IFC and the USD use the same
const DERIVED = config.derived_property; // mean of the four edge depth deviations (dz_mean_m)
const IMPUTED_OPACITY = config.imputed_opacity;
const state = { elements: new Map(), meshes: [], byGuid: new Map(), parameter: DERIVED, range: [-1, 1] };

function b64bytes(text) {
  const bin = atob(text.trim());
  const out = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
  return out;
}

function value(v) {
  if (v === null || v === undefined) return null;
  return v.value;
}

// {expressID: {guid, name, cls, sets: {setName: {prop: [measure, value]}}}}
function readElements(api, model) {
  const rels = api.GetLineIDsWithType(model, WebIFC.IFCRELDEFINESBYPROPERTIES);
  for (let i = 0; i < rels.size(); i++) {
    const rel = api.GetLine(model, rels.get(i), false);
    const pset = api.GetLine(model, rel.RelatingPropertyDefinition.value, true);
    const props = {};
    for (const p of pset.HasProperties || pset.Quantities || []) {
      const nv = p.NominalValue;
      if (nv) props[p.Name.value] = [nv.name, value(nv)];
      else for (const k of ["LengthValue", "AreaValue", "VolumeValue"]) if (p[k]) props[p.Name.value] = ["QUANTITY", value(p[k])];
    }
    for (const obj of rel.RelatedObjects) {
      let el = state.elements.get(obj.value);
      if (!el) {
        const line = api.GetLine(model, obj.value, false);
        el = { id: obj.value, guid: line.GlobalId.value, name: line.Name ? line.Name.value : "",
          cls: api.GetNameFromTypeCode(line.type).toUpperCase(), sets: {} };
        state.elements.set(obj.value, el);
        state.byGuid.set(el.guid, el);
      }
      el.sets[pset.Name.value] = props;
    }
  }
}

function meshModel(api, model, scene) {
  api.StreamAllMeshes(model, (flat) => {
    const el = state.elements.get(flat.expressID);
    for (let g = 0; g < flat.geometries.size(); g++) {
      const placed = flat.geometries.get(g);
      const geom = api.GetGeometry(model, placed.geometryExpressID);
      const verts = api.GetVertexArray(geom.GetVertexData(), geom.GetVertexDataSize());
      const index = api.GetIndexArray(geom.GetIndexData(), geom.GetIndexDataSize());
      const buf = new THREE.InterleavedBuffer(new Float32Array(verts), 6);
      const bg = new THREE.BufferGeometry();
      bg.setAttribute("position", new THREE.InterleavedBufferAttribute(buf, 3, 0));
      bg.setAttribute("normal", new THREE.InterleavedBufferAttribute(buf, 3, 3));
      bg.setIndex(new THREE.BufferAttribute(new Uint32Array(index), 1));
      geom.delete();
      const c = placed.color;
      const mat = new THREE.MeshLambertMaterial({ color: new THREE.Color().setRGB(c.x, c.y, c.z, THREE.SRGBColorSpace),
        side: THREE.DoubleSide, transparent: c.w < 1, opacity: c.w });
      const mesh = new THREE.Mesh(bg, mat);
      mesh.matrixAutoUpdate = false;
      mesh.matrix.fromArray(placed.flatTransformation);
      mesh.userData.element = el;
      scene.add(mesh);
      state.meshes.push(mesh);
      if (el) el.mesh = mesh;
    }
  });
}

function wallValue(el, key) {
  const set = el.sets[config.pset_name] || {};
  if (key === DERIVED) {
    const v = DZ.map((k) => (set[k] ? set[k][1] : null));
    return v.some((x) => x === null) ? null : v.reduce((a, b) => a + b, 0) / v.length;
  }
  return set[key] ? set[key][1] : null;
}

function walls() {
  return [...state.elements.values()].filter((e) => e.cls === "IFCWALL" && e.mesh);
}

function colourOf(t) {
  const table = config.colours;
  const x = (Math.max(-1, Math.min(1, t)) + 1) / 2 * (table.length - 1);
  const i = Math.min(table.length - 2, Math.floor(x));
  const f = x - i;
  return table[i].map((c, k) => c + f * (table[i + 1][k] - c));
}

function measureOf(key) {
  if (key === DERIVED) return "IFCLENGTHMEASURE";
  for (const w of walls()) {
    const p = (w.sets[config.pset_name] || {})[key];
    if (p) return p[0];
  }
  return null;
}

function setParameter(key) {
  state.parameter = key;
  const vals = walls().map((w) => wallValue(w, key)).filter((v) => v !== null);
  const s = Math.max(1e-12, ...vals.map(Math.abs));
  state.range = [-s, s];
  for (const w of walls()) {
    const v = wallValue(w, key);
    const rgb = colourOf(v === null ? 0 : v / s);
    w.mesh.material.color.setRGB(rgb[0], rgb[1], rgb[2], THREE.SRGBColorSpace);
    const status = (w.sets[config.pset_name] || {}).MeasurementStatus;
    const imputed = status && status[1] === "imputed";
    w.mesh.material.transparent = imputed;
    w.mesh.material.opacity = imputed ? IMPUTED_OPACITY : 1;
  }
  drawLegend(key);
  if (state.render) state.render();
}

function drawLegend(key) {
  const canvas = document.getElementById("legend-bar");
  const ctx = canvas.getContext("2d");
  for (let x = 0; x < canvas.width; x++) {
    const rgb = colourOf((x / (canvas.width - 1)) * 2 - 1).map((c) => Math.round(c * 255));
    ctx.fillStyle = `rgb(${rgb[0]},${rgb[1]},${rgb[2]})`;
    ctx.fillRect(x, 0, 1, canvas.height);
  }
  const unit = UNIT[measureOf(key)] ?? "";
  const fmt = (v) => `${v.toPrecision(3)} ${unit}`.trim();
  document.getElementById("legend-min").textContent = fmt(state.range[0]);
  document.getElementById("legend-mid").textContent = fmt(0);
  document.getElementById("legend-max").textContent = fmt(state.range[1]);
}

function parameterChoices() {
  const keys = new Set();
  for (const w of walls()) {
    for (const [k, [m]] of Object.entries(w.sets[config.pset_name] || {})) if (m in UNIT) keys.add(k);
  }
  const select = document.getElementById("parameter");
  for (const k of [DERIVED, ...[...keys].sort()]) {
    const o = document.createElement("option");
    o.value = o.textContent = k;
    select.appendChild(o);
  }
  select.value = [...select.options].some((o) => o.value === config.default_property) ? config.default_property : DERIVED;
  select.addEventListener("change", () => setParameter(select.value));
}

function fmtValue([measure, v], sigma) {
  if (typeof v !== "number") return String(v);
  const unit = UNIT[measure] ?? "";
  const s = sigma && typeof sigma[1] === "number" ? ` \u00b1 ${sigma[1].toPrecision(2)}` : "";
  return `${Number(v.toPrecision(6))}${s} ${unit}`.trim();
}

function showProperties(el) {
  if (state.selected && state.selected.mesh) state.selected.mesh.material.emissive.setHex(0x000000);
  state.selected = el;
  if (el.mesh) el.mesh.material.emissive.setHex(0x444444);
  const panel = document.getElementById("properties");
  const rows = [`<h2>${el.name}</h2>`, `<p class="ids">${el.cls} &middot; ${el.guid}</p>`];
  const main = el.sets[config.pset_name] || {};
  const sig = el.sets[config.pset_name + "Uncertainty"] || {};
  for (const key of ["MeasurementStatus", "Coverage"]) {
    if (main[key]) rows.push(`<p class="status">${key}: <b>${fmtValue(main[key])}</b></p>`);
  }
  rows.push("<table>");
  for (const [k, v] of Object.entries(main)) rows.push(`<tr><td>${k}</td><td>${fmtValue(v, sig[k])}</td></tr>`);
  rows.push("</table>");
  for (const [name, props] of Object.entries(el.sets)) {
    if (name === config.pset_name || name === config.pset_name + "Uncertainty") continue;
    rows.push(`<h3>${name}</h3><table>`);
    for (const [k, v] of Object.entries(props)) rows.push(`<tr><td>${k}</td><td>${fmtValue(v)}</td></tr>`);
    rows.push("</table>");
  }
  panel.innerHTML = rows.join("");
  panel.dataset.guid = el.guid;
}

async function main() {
  const api = new WebIFC.IfcAPI();
  const wasmUrl = URL.createObjectURL(new Blob([wasmBytes], { type: "application/wasm" }));
  await api.Init(() => wasmUrl, true);
  const model = api.OpenModel(b64bytes(document.getElementById("hbim-ifc").textContent));
  const view = document.getElementById("view");
  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio);
  renderer.setSize(view.clientWidth, view.clientHeight);
  view.appendChild(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0xf4f4f4);
  scene.add(new THREE.AmbientLight(0xffffff, 1.2));
  const sun = new THREE.DirectionalLight(0xffffff, 1.6);
  sun.position.set(1, 2, 1.5);
  scene.add(sun);
  readElements(api, model);
  meshModel(api, model, scene);
  api.CloseModel(model);
  const box = new THREE.Box3();
  for (const m of state.meshes) { m.updateMatrixWorld(true); box.expandByObject(m); }
  const centre = box.getCenter(new THREE.Vector3());
  const size = box.getSize(new THREE.Vector3()).length();
  const camera = new THREE.PerspectiveCamera(35, view.clientWidth / view.clientHeight, size / 100, size * 10);
  camera.position.copy(centre).add(new THREE.Vector3(0.9, 0.45, 0.9).multiplyScalar(size * 1.1));
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.target.copy(centre);
  controls.update();
  parameterChoices();
  setParameter(document.getElementById("parameter").value);
  const render = () => renderer.render(scene, camera);
  state.render = render;
  controls.addEventListener("change", render);
  const ray = new THREE.Raycaster();
  let down = null;
  renderer.domElement.addEventListener("pointerdown", (e) => { down = [e.clientX, e.clientY]; });
  renderer.domElement.addEventListener("pointerup", (e) => {
    if (!down || Math.hypot(e.clientX - down[0], e.clientY - down[1]) > 4) return; // a drag, not a click
    const r = renderer.domElement.getBoundingClientRect();
    ray.setFromCamera(new THREE.Vector2(((e.clientX - r.left) / r.width) * 2 - 1, -((e.clientY - r.top) / r.height) * 2 + 1), camera);
    const hit = ray.intersectObjects(state.meshes, false).find((h) => h.object.userData.element);
    if (hit) { showProperties(hit.object.userData.element); render(); }
  });
  window.addEventListener("resize", () => {
    camera.aspect = view.clientWidth / view.clientHeight;
    camera.updateProjectionMatrix();
    renderer.setSize(view.clientWidth, view.clientHeight);
    render();
  });
  render();
  // what the page's tests read: element counts and where an element is on the screen
  window.hbimViewer = {
    walls: walls().length, meshes: state.meshes.length, parameter: () => state.parameter, range: () => state.range,
    setParameter,
    // a wall seen in front (a ray through its centre hits it first) and its screen position
    visibleWall: () => {
      const r = renderer.domElement.getBoundingClientRect();
      for (const w of walls()) {
        const p = new THREE.Box3().setFromObject(w.mesh).getCenter(new THREE.Vector3()).project(camera);
        ray.setFromCamera(new THREE.Vector2(p.x, p.y), camera);
        const hit = ray.intersectObjects(state.meshes, false)[0];
        if (hit && hit.object === w.mesh) {
          return { guid: w.guid, x: r.left + ((p.x + 1) / 2) * r.width, y: r.top + ((1 - p.y) / 2) * r.height };
        }
      }
      return null;
    },
  };
  document.getElementById("status").textContent = `${walls().length} walls, ${state.elements.size} elements`;
  document.body.dataset.ready = "1";
}

main().catch((e) => {
  document.getElementById("status").textContent = `error: ${e.message}`;
  console.error(e);
});
